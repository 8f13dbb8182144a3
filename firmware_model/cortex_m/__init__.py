"""The firmware cross-compiled for Cortex-M4 / M0+ and run in an emulator, to measure its cost.

- ``image``: the bundle's ``make emu-<cpu>`` (``emu_harness.c`` + ``emu.ld``), cached per inputs.
- ``memory_map``: regions from the linker script, peripherals as MMIO hooks (``Peripheral``).
- ``timing``: cycles per instruction class of each core; ``classify``: capstone instruction -> class.
- ``emulator``: ``CortexM``, unicorn running an ELF, with the block profiler (``profile.Profile``).
- ``controller``: ``CortexMController``, the harness image behind ``FixedController``'s surface.
- ``crc_unit``: the STM32-style CRC peripheral; ``secoc``: the SecOC MAC / verify profiler.
"""

from firmware_model.cortex_m.controller import CortexMController, profile_golden
from firmware_model.cortex_m.emulator import CortexM
from firmware_model.cortex_m.image import CPUS, arm_gcc_available, build_elf
from firmware_model.cortex_m.profile import Profile
from firmware_model.cortex_m.secoc import EmulatedSecoc, SecocVector, profile_secoc
from firmware_model.cortex_m.timing import timing_table

__all__ = [
    "CPUS", "CortexM", "CortexMController", "EmulatedSecoc", "Profile", "SecocVector", "arm_gcc_available",
    "build_elf", "profile_golden", "profile_secoc", "timing_table",
]
