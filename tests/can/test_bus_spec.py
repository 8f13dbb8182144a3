"""Bus selection: command line over python-can's environment over its config file over auto;
python-can's ``virtual`` interface opened in-process; one-line errors for every refusal."""

from __future__ import annotations

import can
import can.util
import pytest

from hil.can.transport import BusOpenError, BusSpec, open_bus
from hil.can.transport.bus_spec import (
    check_multi_process,
    open_spec,
    python_can_config,
    resolve_bus_spec,
    socketcan_available,
)

ENV_KEYS = ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG")


@pytest.fixture
def clean_config(monkeypatch, tmp_path):
    """No python-can environment, can.rc, or config file but the test's own ``can.ini``."""
    for key in ENV_KEYS:
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setattr(can, "rc", {})
    path = tmp_path / "can.ini"
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(path)])
    return path


def test_nothing_configured_gives_auto(clean_config) -> None:
    assert resolve_bus_spec() == BusSpec("auto", None, None, "default")


def test_config_file_is_used_without_command_line_or_environment(clean_config) -> None:
    clean_config.write_text("[default]\ninterface = virtual\nchannel = lab\nbitrate = 500000\n")
    assert resolve_bus_spec() == BusSpec("virtual", "lab", 500000, "python-can config")


def test_environment_beats_config_file_key_by_key(clean_config, monkeypatch) -> None:
    clean_config.write_text("[default]\ninterface = virtual\nchannel = lab\nbitrate = 500000\n")
    monkeypatch.setenv("CAN_CHANNEL", "bench")
    monkeypatch.setenv("CAN_BITRATE", "1000000")
    assert resolve_bus_spec() == BusSpec("virtual", "bench", 1000000, "python-can config")


def test_command_line_beats_environment_and_file(clean_config, monkeypatch) -> None:
    clean_config.write_text("[default]\ninterface = pcan\nchannel = PCAN_USBBUS1\n")
    monkeypatch.setenv("CAN_INTERFACE", "kvaser")
    assert resolve_bus_spec("virtual", "mine", 250000) == BusSpec("virtual", "mine", 250000, "command line")
    # a channel that names its interface needs nothing from the config
    assert resolve_bus_spec(channel="vcan1").interface == "socketcan"
    assert resolve_bus_spec(channel="uds:/tmp/x.sock").interface == "flexlink_uds"
    # a bare adapter channel takes the configured interface, the command-line bitrate wins
    assert resolve_bus_spec(channel="PCAN_USBBUS2", bitrate=125000) == BusSpec(
        "kvaser", "PCAN_USBBUS2", 125000, "python-can config")


def test_python_can_config_reads_the_legacy_bustype_key(clean_config) -> None:
    clean_config.write_text("[default]\nbustype = virtual\nchannel = old\n")
    assert python_can_config() == {"interface": "virtual", "channel": "old"}


@pytest.mark.parametrize("kwargs, field", [
    (dict(interface="pcann", channel="x"), "interface = 'pcann'"),
    (dict(interface="pcan"), "channel is missing"),
    (dict(channel="PCAN_USBBUS1"), "does not name its interface"),
    (dict(interface="virtual", channel="x", bitrate=2_000_000), "bitrate = 2000000"),
    (dict(interface="virtual", channel="x", bitrate=0), "bitrate = 0"),
])
def test_bad_bus_options_are_refused_naming_the_field(clean_config, kwargs, field) -> None:
    with pytest.raises(ValueError, match=field.replace("(", r"\(")):
        resolve_bus_spec(**kwargs)


def test_virtual_interface_opens_in_process_and_carries_frames() -> None:
    spec = resolve_bus_spec("virtual", "flexlink-test-bus")
    with open_bus(spec) as a, open_bus(spec) as b:
        a.send(can.Message(arbitration_id=0x688, data=bytes(range(8)), is_extended_id=False))
        got = b.recv(timeout=1.0)
    assert got is not None and got.arbitration_id == 0x688 and bytes(got.data) == bytes(range(8))


@pytest.mark.parametrize("interface, words", [("virtual", "cannot cross processes"),
                                              ("slcan", "one process only"), ("gs_usb", "one process only")])
def test_multi_process_runs_refuse_in_process_and_single_process_adapters(interface, words) -> None:
    with pytest.raises(ValueError, match=words):
        check_multi_process(BusSpec(interface, "x"), "hil run")
    check_multi_process(BusSpec("socketcan", "vcan0"), "hil run")
    check_multi_process(BusSpec("pcan", "PCAN_USBBUS1"), "hil run")


def test_missing_backend_library_is_one_line() -> None:
    try:
        import usb  # noqa: F401
        pytest.skip("pyusb is installed here")
    except ImportError:
        pass
    with pytest.raises(BusOpenError, match="interface 'gs_usb' is not installed") as info:
        open_spec(BusSpec("gs_usb", "0"))
    assert "\n" not in str(info.value)


@pytest.mark.skipif(socketcan_available(), reason="this kernel has SocketCAN")
def test_socketcan_on_a_kernel_without_it_is_one_line() -> None:
    with pytest.raises(BusOpenError, match="SocketCAN is not available on this kernel"):
        open_bus("vcan0")


@pytest.mark.vcan
@pytest.mark.skipif(not socketcan_available(), reason="no SocketCAN here")
def test_missing_socketcan_interface_is_named() -> None:
    with pytest.raises(BusOpenError, match="'vcan7' does not exist"):
        open_bus("vcan7")
