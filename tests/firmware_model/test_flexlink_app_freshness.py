"""Protocol version 5 in the C controller node (flexlink_app.c on the host-test board) against the Python node core:
the trip counter in the board's NVM page (flexlink_nvm.c over the board's driver), the trip sync, the authenticated
TorqueCommand, frame for frame; and the replay across a power cycle refused by the C node.

The C node's page is a RAM page with the flash rules (board_host.c); the Python node's is a file
(``hil.can.freshness_store``): both start from the same commissioned image and must leave the same image.
"""

from __future__ import annotations

import math
import shutil

import can
import pytest

from firmware_model.app_host import AppHost, build_app_host
from firmware_model.config import ControllerConfig
from firmware_model.fixed_controller import FixedController
from hil.can.contract import ModeCode
from hil.can.freshness import trip_fv
from hil.can.freshness_store import NvmCounter
from hil.can.protocol import DBC_PATH, Decoder, Encoder, frame_id
from hil.can.secoc import Key, SecOcReceiver, SecOcSender, TripFollower
from hil.nodes.controller_node import ControllerNode

RAW_KEY = bytes(range(16))
KEY = Key(RAW_KEY)
PERIOD_US = 8000
SENSOR_TIMEOUT_US = 50_000

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no host gcc")


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    return build_app_host(ControllerConfig(), tmp_path_factory.mktemp("app-host"), DBC_PATH)


class Nodes:
    """The Python node (NVM page file) and the C node (RAM page of the same image), fed the same frames; the
    host and the plant follow the trip sync of the C node."""

    def __init__(self, library, page_file):
        image = page_file.read_bytes()
        self.py = ControllerNode(FixedController(ControllerConfig()), key=KEY, sensor_timeout_s=SENSOR_TIMEOUT_US / 1e6,
                                 clock=lambda: 0.0, freshness=NvmCounter.open(page_file))
        self.c = AppHost(library, RAW_KEY, SENSOR_TIMEOUT_US, nvm_page=image)
        self.plant, self.host = Encoder(0), Encoder(0)
        self.plant_secoc, self.host_secoc = SecOcSender(KEY), SecOcSender(KEY)
        self.followers = (TripFollower(KEY, self.plant_secoc), TripFollower(KEY, self.host_secoc))
        self.sent = []

    def _hear(self, frames):
        for arbitration_id, data in frames:
            for follower in self.followers:
                follower.on_frame(_frame_of(arbitration_id, data))
        self.sent += frames

    def frame(self, frame, now_us):
        py = [(f.arbitration_id, bytes(f.data)) for f in self.py.on_frame(frame, now_us / 1e6)]
        c = self.c.frame(frame.arbitration_id, bytes(frame.data), now_us)
        assert c == py, f"at {now_us} us, frame {frame.arbitration_id:#x}"
        self._hear(c)
        return c

    def poll(self, now_us):
        py = [(f.arbitration_id, bytes(f.data)) for f in self.py.poll(now_us / 1e6)]
        c = self.c.poll(now_us)
        assert c == py, f"poll at {now_us} us"
        self._hear(c)
        return c

    def mode(self, command, now_us):
        frame = self.host.encode("ModeCommand", {"command": int(command)})
        frames = self.host_secoc.secure("ModeCommand", frame)
        return frames, [out for f in frames for out in self.frame(f, now_us)]

    def sample(self, k, now_us):
        sensor = self.plant.encode("SensorFrame", {"encoder_counts": round(300 * math.sin(0.05 * k)),
                                                   "strain_adc_0": 7 * k % 300}, counter=k % 16)
        auth = self.plant_secoc.authenticate("SensorFrame", [sensor], fv=self.plant_secoc.trip_fv(k))
        out = self.frame(sensor, now_us) + self.frame(auth, now_us + 100)
        return out + self.poll(now_us + 600)


def _of(frames, name):
    return [data for i, data in frames if i == frame_id(name)]


def test_with_a_trip_counter_the_c_node_sends_what_the_python_node_sends(library, tmp_path):
    page = tmp_path / "nvm.bin"
    NvmCounter.open(page)  # commissioned: trip 0 in entry 0
    nodes = Nodes(library, page)
    assert nodes.py.trip == nodes.c.stats()["trip"] == 1 and nodes.c.stats()["nvm_status"] == 0
    assert nodes.c.nvm_image() == page.read_bytes()  # the same log entry written by C and by Python
    nodes.poll(0)
    assert nodes.host_secoc.trip == nodes.plant_secoc.trip == 1  # the first heartbeat's sync
    nodes.mode(ModeCode.ENABLE, 1000)
    for k in range(30):
        out = nodes.sample(k, 10_000 + k * PERIOD_US)
        torque, auths = _of(out, "TorqueCommand"), _of(out, "SecOcAuth")
        assert len(torque) == 1  # every TorqueCommand authenticated at 8 ms, its SecOcAuth right behind it
        assert Decoder(0).decode(_frame("SecOcAuth", auths[0])).signals["secured_message"] == 5
    receiver = SecOcReceiver(KEY, trip=1)  # the plant's check of the C node's torque stream
    decoder = Decoder(0, ("TorqueCommand", "SecOcAuth"))
    verified = 0
    for arbitration_id, data in nodes.sent:
        decoded = decoder.decode(_frame_of(arbitration_id, data))
        if decoded is None:
            continue
        if decoded.name == "TorqueCommand":
            receiver.offer("TorqueCommand", [decoded.raw()])
        elif decoded.signals["secured_message"] == 5:
            verified += receiver.verify(decoded) is not None
    assert verified == 30 and receiver.last_fv["TorqueCommand"] == trip_fv(1, 30)
    nodes.mode(ModeCode.RESET, 300_000)  # the reset's stop, authenticated at once: identical too
    assert nodes.c.stats()["sent"] == nodes.py.counters()["sent"]


def _frame_of(arbitration_id, data):
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


def _frame(name, data):
    return _frame_of(frame_id(name), data)


def test_the_c_node_refuses_an_enable_recorded_before_its_power_cycle_and_a_legit_one_arms(library, tmp_path):
    page = tmp_path / "nvm.bin"
    NvmCounter.open(page)
    c = AppHost(library, RAW_KEY, SENSOR_TIMEOUT_US, nvm_page=page.read_bytes())
    host, encoder = SecOcSender(KEY), Encoder(0)
    follower = TripFollower(KEY, host)
    for arbitration_id, data in c.poll(0):
        follower.on_frame(_frame_of(arbitration_id, data))
    enable = host.secure("ModeCommand", encoder.encode("ModeCommand", {"command": int(ModeCode.ENABLE)}))
    for frame in enable:
        c.frame(frame.arbitration_id, bytes(frame.data), 1000)
    assert c.stats()["state"] == 2 and c.stats()["trip"] == 1  # RUN in trip 1
    image = c.nvm_image()
    restarted = AppHost(library, RAW_KEY, SENSOR_TIMEOUT_US, nvm_page=image)  # the power cycle, the same page
    assert restarted.stats()["trip"] == 2
    for frame in enable:  # the recording
        assert restarted.frame(frame.arbitration_id, bytes(frame.data), 2000) == []
    assert restarted.stats()["state"] == 0 and restarted.stats()["unauthenticated"] == 1
    synced = False
    for now_us in (3000, 103_000):  # E2E takes the restarted heartbeat counter from its second frame, the sync with it
        for arbitration_id, data in restarted.poll(now_us):
            synced |= follower.on_frame(_frame_of(arbitration_id, data))
    assert synced and host.trip == 2
    for frame in host.secure("ModeCommand", encoder.encode("ModeCommand", {"command": int(ModeCode.ENABLE)})):
        restarted.frame(frame.arbitration_id, bytes(frame.data), 104_000)
    assert restarted.stats()["state"] == 2 and restarted.stats()["unauthenticated"] == 1


def test_a_board_without_an_nvm_page_is_trip_0_and_a_blank_page_too(library):
    assert AppHost(library, RAW_KEY, SENSOR_TIMEOUT_US).stats()["trip"] == 0
    blank = AppHost(library, RAW_KEY, SENSOR_TIMEOUT_US, nvm_page=b"\xff" * 2048)
    assert blank.stats()["trip"] == 0 and blank.stats()["nvm_status"] == 1  # FLEXLINK_NVM_BLANK: never commissioned
    assert blank.nvm_image() == b"\xff" * 2048
