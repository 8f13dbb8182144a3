"""The memory map of an emulated Cortex-M: memory regions from the linker script, peripherals as MMIO hooks.

``Region`` s come from the ``MEMORY`` block of a GNU ld script (``memory_regions``: the image's
own ``emu.ld``, so the emulator maps exactly what the linker placed). A ``Peripheral`` is any
object with a ``base``, a ``size`` and ``read`` / ``write`` of a register at a byte offset; the
emulator maps it as an MMIO range. A peripheral that holds the bus (a CRC unit, a flash
controller) reports the cycles it stalled the core through ``take_wait_cycles``; the profiler adds
them to the call that caused them, as the class ``"<name> wait"`` of the function ``wait_function``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol


@dataclass(frozen=True)
class Region:
    """A RAM or flash range [bytes] mapped read/write/execute (the emulator does not enforce ``rx``)."""

    name: str
    base: int
    size: int


class Peripheral(Protocol):
    """A memory-mapped device: registers at byte offsets from ``base``, ``size`` bytes of address space."""

    name: str
    base: int
    size: int
    wait_function: str

    def read(self, offset: int, size: int) -> int:
        """The value of the register at ``offset`` (an access of ``size`` bytes)."""

    def write(self, offset: int, size: int, value: int) -> None:
        """Store ``value`` (``size`` bytes) to the register at ``offset``."""

    def take_wait_cycles(self) -> int:
        """Bus cycles the core waited on this device since the last call (then zero)."""


@dataclass
class MemoryMap:
    """The regions and peripherals one emulated image sees."""

    regions: tuple[Region, ...]
    peripherals: list[Peripheral] = field(default_factory=list)

    def region(self, name: str) -> Region:
        """The region called ``name`` (``KeyError`` if the map has none)."""
        for r in self.regions:
            if r.name == name:
                return r
        raise KeyError(name)


_MEMORY = re.compile(r"MEMORY\s*\{(.*?)\}", re.S)
_REGION = re.compile(r"(\w+)\s*\([rwx]+\)\s*:\s*ORIGIN\s*=\s*(0x[0-9A-Fa-f]+|\d+)\s*,\s*LENGTH\s*=\s*(0x[0-9A-Fa-f]+|\d+)")


def memory_regions(linker_script: Path) -> tuple[Region, ...]:
    """The ``MEMORY`` regions of a GNU ld script (``ORIGIN`` / ``LENGTH`` as numbers, no K/M suffixes)."""
    block = _MEMORY.search(linker_script.read_text())
    if block is None:
        raise ValueError(f"{linker_script}: no MEMORY block")
    regions = tuple(Region(name, int(base, 0), int(size, 0)) for name, base, size in _REGION.findall(block.group(1)))
    if not regions:
        raise ValueError(f"{linker_script}: MEMORY names no region")
    return regions
