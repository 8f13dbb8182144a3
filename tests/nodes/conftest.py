"""The buses the third-party-master interop tests run over: python-can's in-process ``virtual`` bus, the
project's UDS broker (``hil.can.transport``) and vcan0 (``@pytest.mark.vcan``, in the VM)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import can
import pytest

from hil.can.transport import open_bus, start_broker


@pytest.fixture(params=["virtual", "uds", pytest.param("vcan0", marks=pytest.mark.vcan)])
def bus_factory(request, tmp_path_factory) -> Iterator[Callable[[], can.BusABC]]:
    """A function opening one more bus on the same channel (each sees the frames of the others)."""
    if request.param == "virtual":
        name = f"flexlink-interop-{request.node.name}"
        yield lambda: can.Bus(interface="virtual", channel=name)
    elif request.param == "uds":
        with start_broker(tmp_path_factory.mktemp("uds") / "bus.sock") as broker:
            yield lambda: open_bus(broker.channel)
    else:
        yield lambda: open_bus("vcan0")
