"""Shared pytest configuration: the ``vcan`` marker skips unless SocketCAN vcan0 can be bound; the echo image
of the image runner's tests (``echo_image``); a damaged CAN stream for the decoders' tests (``damage_frames``)."""

from __future__ import annotations

import shutil
import socket
import subprocess
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import can
import numpy as np
import pytest

ECHO_DIR = Path(__file__).parent / "firmware_model" / "echo_image"
FRAME_DAMAGES = ("corrupted", "short", "lost", "repeated", "foreign", "extended", "remote")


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


def _damaged(frames: Iterable[can.Message], rng: np.random.Generator,
             probabilities: Mapping[str, float]) -> list[can.Message]:
    """Copies of ``frames`` with each damage of ``FRAME_DAMAGES`` drawn per frame at its probability: random
    8-byte payload, cut to 5 bytes, dropped, sent twice, another node id (foreign), extended id, remote frame."""
    edges = np.cumsum([probabilities.get(kind, 0.0) for kind in FRAME_DAMAGES])
    out = []
    for frame in frames:
        frame = can.Message(arbitration_id=frame.arbitration_id, data=bytes(frame.data), timestamp=frame.timestamp,
                            is_extended_id=False)
        index = int(np.searchsorted(edges, rng.random(), side="right"))
        out.extend(_damage(frame, FRAME_DAMAGES[index] if index < len(FRAME_DAMAGES) else None, rng))
    return out


def _damage(frame: can.Message, kind: str | None, rng: np.random.Generator) -> list[can.Message]:
    """What one damage of ``FRAME_DAMAGES`` (or none) makes of ``frame`` on the bus."""
    if kind == "corrupted":
        frame.data = bytearray(rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
    elif kind == "short":
        frame.data, frame.dlc = frame.data[:5], 5
    elif kind == "lost":
        return []
    elif kind == "repeated":
        return [frame, frame]
    elif kind == "foreign":
        frame.arbitration_id ^= 1
    elif kind == "extended":
        frame.is_extended_id = True
    elif kind == "remote":
        frame = can.Message(arbitration_id=frame.arbitration_id, is_remote_frame=True, dlc=8, is_extended_id=False,
                            timestamp=frame.timestamp)
    return [frame]


@pytest.fixture(scope="session")
def damage_frames() -> Callable[[Iterable[can.Message], np.random.Generator, Mapping[str, float]], list[can.Message]]:
    """``damage_frames(frames, rng, probabilities)``: the stream with corrupted, short, lost, repeated, foreign,
    extended and remote frames among them (``probabilities``: per kind of ``FRAME_DAMAGES``, per frame)."""
    return _damaged
