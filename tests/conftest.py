"""Shared pytest configuration: the ``vcan`` marker skips unless SocketCAN vcan0 can be bound; the echo image
of the image runner's tests (``echo_image``)."""

from __future__ import annotations

import shutil
import socket
import subprocess
from pathlib import Path

import pytest

ECHO_DIR = Path(__file__).parent / "firmware_model" / "echo_image"


def vcan0_available() -> bool:
    """True when a raw CAN socket can be bound to vcan0 on this kernel."""
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
            sock.bind(("vcan0",))
    except OSError:
        return False
    return True


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if vcan0_available():
        return
    skip = pytest.mark.skip(reason="no SocketCAN vcan0 here; .ci/run runs these inside ../shared/vcan-vm")
    for item in items:
        if "vcan" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def echo_image(tmp_path_factory) -> dict[str, Path]:
    """``firmware_model/echo_image/echo.c`` built for the emulated board (``elf``, linker ``map``, GCC's stack
    usage ``su``, linker script ``ld``); skipped without arm-none-eabi-gcc."""
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed (CI: apt-get install -y gcc-arm-none-eabi)")
    out = tmp_path_factory.mktemp("echo")
    elf, map_path = out / "echo.elf", out / "echo.map"
    subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-O2", "-ffreestanding", "-nostdlib",
                    "-fstack-usage", "-T", str(ECHO_DIR / "echo.ld"), f"-Wl,-Map={map_path}", "-o", str(elf),
                    str(ECHO_DIR / "echo.c")], check=True, cwd=out, capture_output=True)
    return {"elf": elf, "map": map_path, "su": next(out.glob("*.su")), "ld": ECHO_DIR / "echo.ld"}
