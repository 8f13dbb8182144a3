"""Every external symbol the C defines carries its owner's prefix (``nm`` on the built objects).

``flexctl_`` for the controller library (the fixed-point and table twins too: C
``flexctl_<fixed.py / tables.py name>``), ``flexlink_`` for the bus code (E2E, SecOC, the
cantools-generated ``flexlink_can_*`` and the application ``flexlink_app_*``), ``hal_`` for the board
layer. Outside the prefixes: the image's start-up code (``main``, ``Reset_Handler``, the interrupt
handlers the vector table names) and ``memcpy`` / ``memset`` (the emulator harness's and the image's,
which the compiler calls in a build without libc).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from firmware_model.c_bundle import export_bundle
from firmware_model.config import ControllerConfig
from hil.can.protocol import DBC_PATH

PREFIXES = ("flexctl_", "flexlink_", "hal_")
OUTSIDE = {"startup_m4.o": {"main", "Reset_Handler", "memcpy", "memset"}, "emu_harness.o": {"memcpy", "memset"},
           "board_hil.o": {"CAN_RX_IRQHandler", "CONTROL_TIMER_IRQHandler"},
           "board_drive.o": {"CAN_RX_IRQHandler", "CONTROL_TIMER_IRQHandler"}}


def unprefixed(nm: str, path: Path, *options: str) -> set[str]:
    """The defined external symbols of ``path`` (``nm -g --defined-only``) without an allowed prefix."""
    out = subprocess.run([nm, "-g", "--defined-only", *options, str(path)], check=True, capture_output=True, text=True)
    names = {line.split()[-1] for line in out.stdout.splitlines() if line.strip()}
    return {n for n in names if not n.startswith(PREFIXES)} - OUTSIDE.get(path.name, set())


@pytest.fixture(scope="module")
def bundle(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("symbols")
    export_bundle(out, ControllerConfig(), None, DBC_PATH, golden_steps=0)
    return out


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc not installed")
def test_cortex_m_objects_define_only_prefixed_symbols(bundle: Path) -> None:
    for target in (["cortex-m4", "emu-cortex-m4", "image"], ["image", "BOARD=drive"]):
        subprocess.run(["make", "-C", str(bundle), "-s", *target], check=True, capture_output=True)
    objects = [p for p in sorted((bundle / "build" / "cortex-m4").glob("*.o")) if p.name != "flexctl_all.o"]
    objects.append(bundle / "build" / "emu-cortex-m4" / "emu_harness.o")
    objects += sorted((bundle / "build" / "image-hil" / "board").glob("*.o"))
    objects.append(bundle / "build" / "image-drive" / "board" / "board_drive.o")
    assert {"flexctl.o", "fixed.o", "tables.o", "flexlink_can.o", "flexlink_app.o", "startup_m4.o", "board_hil.o",
            "board_emu.o", "board_drive.o"} <= {p.name for p in objects}
    found = {p.name: unprefixed("arm-none-eabi-nm", p) for p in objects}
    assert {name: names for name, names in found.items() if names} == {}


@pytest.mark.skipif(shutil.which("nm") is None or shutil.which("gcc") is None, reason="no host gcc / nm")
def test_host_library_exports_only_prefixed_symbols(bundle: Path) -> None:
    subprocess.run(["make", "-C", str(bundle), "-s", "build/libflexctl.so"], check=True, capture_output=True)
    names = unprefixed("nm", bundle / "build" / "libflexctl.so", "-D")
    assert {n for n in names if not n.startswith("_")} == set()
