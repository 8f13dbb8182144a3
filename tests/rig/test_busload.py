"""Bus load: worst-case frame length, the planned load of a scenario against the frames the nodes send."""

import random

import pytest

from hil.can.protocol import Encoder
from hil.can.secoc import Key, SecOcSender
from hil.core.reference import parse_reference
from hil.core.settings import prepare
from hil.nodes.controller_node import ControllerNode
from hil.nodes.plant_node import PlantNode
from hil.rig.busload import WORST_FRAME_BITS, frame_bits, planned_load
from hil.rig.scenario import scenario_from_dict, with_overrides

MIN_FRAME_BITS_8_BYTES = 1 + 11 + 3 + 4 + 64 + 15 + 10 + 3  # no stuff bit at all


def test_every_8_byte_frame_lies_between_the_unstuffed_and_the_worst_case_length():
    rng = random.Random(7)
    lengths = [frame_bits(rng.randrange(0x800), rng.randbytes(8)) for _ in range(3000)]
    lengths += [frame_bits(0, bytes(8)), frame_bits(0x7FF, b"\xff" * 8)]
    assert MIN_FRAME_BITS_8_BYTES <= min(lengths) and max(lengths) <= WORST_FRAME_BITS == 135
    assert frame_bits(0, bytes(8)) > frame_bits(0x2AA, b"\x55" * 8)  # long runs are stuffed, alternating bits not


def _frames_per_s(period_s: float, seconds: float = 1.0) -> float:
    """Frames the two node cores send in ``seconds`` of a loop in which every sample is answered."""
    scenario = scenario_from_dict(with_overrides({"name": "load"}, period_s=period_s, bitrate_bps=1_000_000))
    parts = prepare(scenario.settings)
    key = Key(bytes(16))
    plant = PlantNode(parts.plant, parse_reference(scenario.settings.reference), key=key)
    controller = ControllerNode(parts.controller, key=key)
    enable = SecOcSender(key).secure("ModeCommand", Encoder(0).encode("ModeCommand", {"command": 1}))
    sent = sum(len(controller.on_frame(frame, 0.0)) for frame in enable) - 1  # its ParamAck: once, not per second
    for k in range(round(seconds / period_s)):
        now = k * period_s
        frames = plant.begin_sample(now)
        for frame in frames:
            for answer in controller.on_frame(frame, now):
                sent += 1
                plant.on_frame(answer, now)
        sent += len(frames) + len(plant.end_sample()) + len(controller.poll(now + period_s / 2))
    return sent / seconds


@pytest.mark.parametrize("period_s", [0.008, 0.001])
def test_planned_frames_per_second_bound_what_the_nodes_send(period_s):
    planned = planned_load(scenario_from_dict(with_overrides({"name": "p"}, period_s=period_s,
                                                             bitrate_bps=1_000_000)).settings, 1_000_000)
    sent = _frames_per_s(period_s)
    assert sent <= planned.frames_per_s <= sent * 1.05  # an upper bound, and a tight one


def test_a_period_the_bitrate_cannot_carry_is_refused_before_anything_runs():
    with pytest.raises(ValueError, match=r"scenario bus load: period_s = 0.001 needs 4436 frames/s, .* = 120% of "
                                         r"bitrate_bps = 500000; allowed <= 60%"):
        scenario_from_dict(with_overrides({"name": "fast"}, period_s=0.001))
    assert scenario_from_dict(with_overrides({"name": "fast"}, period_s=0.001, bitrate_bps=1_000_000)).bitrate_bps \
        == 1_000_000
    with pytest.raises(ValueError, match=r"bitrate_bps = 2000000 is out of range; allowed an integer 10000 <= "):
        scenario_from_dict(with_overrides({"name": "fast"}, bitrate_bps=2_000_000))
