"""Property test on both node cores: random frames among the genuine ones never crash a core, every frame is
counted exactly once, the plant never takes torque from a frame that does not say RUN, and nothing without
the key changes the controller's state or parameters."""

import random

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_model.interface import ControllerState
from hil.can.contract import ModeCode
from hil.can.protocol import Encoder
from hil.can.secoc import Key, SecOcSender
from hil.core.settings import SimSettings, prepare
from hil.nodes.controller_node import ControllerNode
from hil.nodes.fuzz import check_accounting, plant_takes, random_frames
from hil.nodes.plant_node import PlantNode

KEY = Key(bytes(range(16)))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), per_sample=st.integers(0, 6))
def test_random_frames_never_crash_the_cores_and_are_counted_once(seed, per_sample):
    parts = prepare(SimSettings(controller="fixed", duration_s=5.0))
    plant = PlantNode(parts.plant, parts.reference, key=KEY)
    controller = ControllerNode(parts.controller, key=KEY)
    for frame in SecOcSender(KEY).secure("ModeCommand", Encoder(0).encode("ModeCommand", {"command": ModeCode.ENABLE})):
        controller.on_frame(frame, 0.0)
    config = controller.controller.config
    rng = random.Random(seed)
    fuzz = random_frames(rng, Key(bytes(16)), 60 * per_sample)  # the attacker's key is not the deployment's
    now = 0.0
    for _ in range(60):
        now += 0.008
        frames = plant.begin_sample(now) + [next(fuzz) for _ in range(per_sample)]
        rng.shuffle(frames)
        for frame in frames:
            assert not plant_takes(plant, frame, now)[1]
            for answer in controller.on_frame(frame, now):
                plant.on_frame(answer, now)
        for frame in controller.poll(now):
            plant.on_frame(frame, now)
        for frame in plant.end_sample():
            controller.on_frame(frame, now)
    check_accounting(plant.counters())
    check_accounting(controller.counters())
    assert controller.secoc.stats.authenticated >= 1  # the genuine enable
    assert controller.controller.config == config  # no forged parameter write got through
    assert controller.stats.mode_accepted == 1 and controller.state in (ControllerState.RUN, ControllerState.FAULT)
