"""The emulator image: the bundle's controller and SecOC sources with ``emu_harness.c``, linked by ``emu.ld``.

``build_elf`` writes the bundle of a configuration (``c_bundle.write_generated``) and runs its
Makefile's ``emu-<cpu>`` target (``arm-none-eabi-gcc -mcpu=<cpu> -mthumb -O2``, soft-float ABI,
no libc, libgcc for the helpers the compiler calls: on M0+ ``__aeabi_lmul``, ``__aeabi_idivmod``);
the ELF is cached per sources, configuration, CPU, flags and compiler version.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from collections.abc import Iterable
from pathlib import Path

from firmware_model.build_cache import build_once, inputs_digest
from firmware_model.c_bundle import C_DIR, write_generated
from firmware_model.config import ControllerConfig
from firmware_model.cortex_m.crc_unit import HW_CRC_FLAGS

ARM_GCC = "arm-none-eabi-gcc"
CPUS = ("cortex-m4", "cortex-m0plus")
LINKER_SCRIPT = C_DIR / "emu.ld"
"""The image's memory map (``memory_map.memory_regions`` reads it) and its kept entry points."""


def arm_gcc_available() -> bool:
    """True when ``arm-none-eabi-gcc`` is on PATH."""
    return shutil.which(ARM_GCC) is not None


def default_build_root() -> Path:
    """Where emulator images are cached when the caller names no directory: ``<tmp>/flexlink-emu``."""
    return Path(tempfile.gettempdir()) / "flexlink-emu"


def build_elf(config: ControllerConfig, cpu: str, build_root: str | Path | None = None,
              extra_cflags: Iterable[str] = (), hw_crc: bool = False) -> Path:
    """The ELF of ``make emu-<cpu>`` for ``config`` (built now unless cached under ``build_root``);
    ``hw_crc``: the weight CRC on the emulated CRC unit (``crc_unit.HW_CRC_FLAGS``)."""
    if cpu not in CPUS:
        raise ValueError(f"cpu must be one of {CPUS}")
    flags = " ".join((*extra_cflags, *(HW_CRC_FLAGS if hw_crc else ())))
    version = subprocess.run([ARM_GCC, "--version"], capture_output=True, text=True, check=True).stdout
    root = Path(build_root) if build_root is not None else default_build_root()
    out = root / f"emu-{cpu}-{inputs_digest(C_DIR, config, (cpu, flags, version))}"

    def build(tmp: Path) -> None:
        write_generated(tmp, config, None, None)
        result = subprocess.run(["make", "-C", str(tmp), "-s", f"emu-{cpu}", f"EXTRA_CFLAGS={flags}"],
                                capture_output=True, text=True)
        if result.returncode != 0:
            raise RuntimeError(f"make emu-{cpu} failed in {tmp}:\n{result.stdout}\n{result.stderr}")

    return build_once(out, f"build/emu-{cpu}/flexctl.elf", build)
