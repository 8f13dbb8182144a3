"""The emulator image (firmware_model.cortex_m.image): built by the bundle's Makefile, cached by its inputs."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_model.config import ControllerConfig
from firmware_model.cortex_m.image import arm_gcc_available, build_elf


def test_unknown_cpu_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cpu must be one of"):
        build_elf(ControllerConfig(), "cortex-m7", tmp_path)


@pytest.mark.skipif(not arm_gcc_available(), reason="arm-none-eabi-gcc not installed")
def test_image_is_built_once_per_inputs(emu_root: Path) -> None:
    config = ControllerConfig()
    elf = build_elf(config, "cortex-m4", emu_root)
    assert elf.name == "flexctl.elf" and elf.parent.name == "emu-cortex-m4"
    mtime = elf.stat().st_mtime_ns
    assert build_elf(config, "cortex-m4", emu_root) == elf and elf.stat().st_mtime_ns == mtime
    assert build_elf(config, "cortex-m4", emu_root, hw_crc=True) != elf
