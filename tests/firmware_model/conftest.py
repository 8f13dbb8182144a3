"""Fixtures of the firmware tests: one emulator build directory per session."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def emu_root(tmp_path_factory) -> Path:
    """Where the emulator images of this session are built (``cortex_m.image.build_elf``)."""
    return tmp_path_factory.mktemp("emu-build")
