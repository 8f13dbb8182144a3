"""The emulator's memory map (firmware_model.cortex_m.memory_map): regions from the linker script."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_model.cortex_m.image import LINKER_SCRIPT
from firmware_model.cortex_m.memory_map import MemoryMap, Region, memory_regions


def test_regions_of_the_image_linker_script() -> None:
    regions = memory_regions(LINKER_SCRIPT)
    assert regions == (Region("FLASH", 0x0800_0000, 0x8_0000), Region("RAM", 0x2000_0000, 0x2_0000))
    assert MemoryMap(regions).region("RAM").base == 0x2000_0000
    with pytest.raises(KeyError):
        MemoryMap(regions).region("CCM")


def test_a_script_without_memory_is_refused(tmp_path: Path) -> None:
    script = tmp_path / "x.ld"
    script.write_text("SECTIONS { .text : { *(.text*) } }\n")
    with pytest.raises(ValueError, match="no MEMORY"):
        memory_regions(script)
