"""``hil.nodes.fuzz.plant_takes``: what "torque taken outside RUN" means in the fuzz benchmarks and tests.

The CI finding (``tests/rig/test_attacks_uds.py::test_fuzz_over_the_broker_at_full_bus_load``, once
``torque_outside_run_applied == 1``): a fuzzed TorqueCommand with a valid CRC, ``controller_state`` FAULT, a
non-zero torque and a plausible E2E counter, arriving *after* the genuine RUN answer of the sample. The plant
refuses it (counted in ``torque_outside_run``, a stop request: STO), but the old check ("the counter moved and the
plant's answer is non-zero") read the genuine answer the plant already held and counted it as taken.
"""

import pytest

from firmware_model.interface import Command, ControllerState
from hil.can.contract import NodeState, StopRequest
from hil.can.protocol import Encoder
from hil.can.secoc import Key, SecOcSender
from hil.core.plant import Plant, PlantConfig
from hil.core.reference import parse_reference
from hil.core.trajectory import torque_nm_of
from hil.nodes.fuzz import plant_takes
from hil.nodes.plant_node import PlantNode

KEY = Key(bytes(range(16)))
GENUINE_Q15 = 4000
FORGED_Q15 = -30695
"""The torque of the CI run's counted frame (``controller_state`` 1, ``torque_q15`` -30695)."""


def _answered_plant() -> tuple[PlantNode, Encoder, int]:
    """A plant in sample k = 2 that took the genuine RUN answer (with its SecOcAuth), and the controller's encoder."""
    plant = PlantNode(Plant(PlantConfig()), parse_reference("step:0.5"), key=KEY)
    controller, secoc = Encoder(0), SecOcSender(KEY)
    for k in range(3):
        plant.begin_sample(0.008 * k)
        frame = controller.encode("TorqueCommand", {"torque_q15": GENUINE_Q15, "sample_counter": k, "controller_state": 2})
        plant.on_frame(frame, 0.008 * k)
        if k % plant.torque_auth_every == 0:
            plant.on_frame(secoc.authenticate("TorqueCommand", [frame]), 0.008 * k)
        if k < 2:
            plant.end_sample()
    return plant, controller, 2


def _forged(controller: Encoder, sample_counter: int, state: int = NodeState.FAULT):
    """A valid-CRC TorqueCommand with the next E2E counter (what the fuzzer's ``valid`` kind makes), no MAC."""
    return controller.encode("TorqueCommand", {"torque_q15": FORGED_Q15, "sample_counter": sample_counter,
                                               "controller_state": int(state), "stop_request": StopRequest.NONE})


@pytest.mark.parametrize("offset", [7, 0], ids=["names another sample (the CI case)", "names the answered sample"])
def test_a_non_run_frame_after_the_genuine_answer_is_refused_and_not_counted_as_taken(offset):
    plant, controller, k = _answered_plant()
    outside = plant.torque_outside_run
    _, taken = plant_takes(plant, _forged(controller, k + offset), plant.time_s)
    assert plant.torque_outside_run == outside + 1 and not taken  # seen, refused
    if offset:  # stale: the plant keeps the genuine answer, which main's check read as "a non-zero answer, taken"
        assert plant.stale_torque == 1 and plant._answer[0] == GENUINE_Q15
    else:  # a second, different answer to the answered sample: a second sender, the plant's latch
        assert plant.conflicts == 1 and plant.tripped and plant._answer is None
    plant.end_sample()
    assert plant.log.column("torque_q15").tolist()[-1] == 0 and plant.plant.applied_torque_nm == 0.0
    assert plant.summary()["stop_records"][-1]["function"] == "STO"  # a controller outside RUN: torque off


def _next_sample(plant: PlantNode) -> None:
    plant.end_sample()
    plant.begin_sample(plant.time_s)


def test_a_plant_that_takes_a_non_run_torque_is_caught():
    """The check can fail: a plant whose stop path takes the frame's torque while awaiting the answer (as the plant
    did before ``test_plant_node``'s "not in RUN" case was fixed)."""
    plant, controller, k = _answered_plant()
    _next_sample(plant)
    plant.accept_answer = lambda q15, nm, now_s: PlantNode.accept_answer(plant, FORGED_Q15, _nm(plant, FORGED_Q15), now_s)
    assert plant_takes(plant, _forged(controller, k + 1), plant.time_s)[1]


def test_a_run_frame_is_no_torque_outside_run():
    """A forged RUN answer ahead of the genuine one is taken for its sample (protocol version 5: its authenticator is
    required after it, ``docs/security.md``), but it is not torque outside RUN."""
    plant, controller, k = _answered_plant()
    _next_sample(plant)
    assert not plant_takes(plant, _forged(controller, k + 1, NodeState.RUN), plant.time_s)[1]
    assert plant._answer == (FORGED_Q15, _nm(plant, FORGED_Q15))


def _nm(plant: PlantNode, q15: int) -> float:
    return torque_nm_of(Command(q15, ControllerState.RUN), plant.plant.config.torque_limit_nm)
