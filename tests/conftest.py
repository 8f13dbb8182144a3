"""Shared pytest configuration: the ``vcan`` marker skips unless SocketCAN vcan0 can be bound."""

from __future__ import annotations

import socket

import pytest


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
