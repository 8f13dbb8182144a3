"""Issue 23 item 4 against the firmware image (``--controller pil``): an authenticated ModeCommand recorded
before a power cycle of the emulated board is refused after it, because the image's trip counter lives in
the board's NVM page (``flexlink_nvm.c``), and counted; without the page the same replay arms the image (the
hole of protocol version 4). The silenced-controller attack against the image runs over the UDS broker in
``tests/rig/test_attacks_uds.py``."""

import pytest

pytest.importorskip("unicorn", reason="unicorn not installed (pip install -e '.[test]')")

from firmware_model.cortex_m.image_runner import image_target_available  # noqa: E402
from hil.can.contract import ModeCode, NodeState  # noqa: E402
from hil.can.freshness_store import NvmCounter  # noqa: E402
from hil.can.protocol import Encoder  # noqa: E402
from hil.can.secoc import Key, SecOcSender, TripFollower  # noqa: E402
from hil.core.settings import SimSettings, prepare  # noqa: E402
from hil.nodes.pil_node import build_pil_node  # noqa: E402

pytestmark = pytest.mark.skipif(not image_target_available(), reason="arm-none-eabi-gcc / make image not available")

RAW_KEY = bytes(range(16))
KEY = Key(RAW_KEY)


def _boot(config, nvm_file, build_root):
    return build_pil_node(config, RAW_KEY, lockstep=True, sensor_timeout_s=60.0, nvm_file=nvm_file,
                          build_root=build_root)


def _enable_recorded(node):
    """The host follows the image's trip from its first heartbeats' sync, then enables it; returns the frames."""
    host, secoc = Encoder(0), SecOcSender(KEY)
    follower = TripFollower(KEY, secoc)
    for k in range(3):
        for frame in node.poll(0.1 * k):
            follower.on_frame(frame)
    enable = secoc.secure("ModeCommand", host.encode("ModeCommand", {"command": int(ModeCode.ENABLE)}))
    for frame in enable:
        node.on_frame(frame, 0.3)
    return enable, secoc.trip


@pytest.mark.parametrize("nvm", [True, False], ids=["trip counter", "no NVM page"])
def test_a_recorded_enable_after_a_power_cycle_of_the_image(tmp_path, nvm):
    config = prepare(SimSettings(controller="fixed")).config
    nvm_file = tmp_path / "board-nvm.bin" if nvm else None
    if nvm_file is not None:
        NvmCounter.open(nvm_file)  # commissioning writes the page (the image keeps trip 0 on a blank one)
    first = _boot(config, nvm_file, tmp_path / "build")
    enable, trip = _enable_recorded(first)
    assert first.state == NodeState.RUN
    if nvm_file is not None:
        first.runner.save_nvm()
    second = _boot(config, nvm_file, tmp_path / "build")  # the power cycle: RAM gone, the NVM page kept
    before = second.image_stats()["unauthenticated"]
    for frame in enable:
        second.on_frame(frame, 0.0)
    if nvm:
        assert trip >= 1 and second.state == NodeState.INIT  # the recording is of the old trip: refused
        assert second.image_stats()["unauthenticated"] == before + 1
    else:
        assert trip == 0 and second.state == NodeState.RUN  # FVs restart with the board: the replay fits
