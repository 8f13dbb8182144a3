"""``hil.replay``: a lock-step run replays bit for bit; a changed controller does not; truncated and non-HIL files."""

import can
import pytest

from hil.mcap_log import read_run
from hil.protocol import Decoder, frame_id
from hil.replay import parse_settings, replay_run
from hil.run import run_hil
from hil.scenario import scenario_from_dict, with_overrides
from hil.sim_log import write_sim_log
from hil.simulate import SimSettings, simulate


@pytest.fixture(scope="module")
def hil_mcap(tmp_path_factory):
    out = tmp_path_factory.mktemp("hil")
    scenario = scenario_from_dict(with_overrides({"name": "replay", "controller": "fixed", "duration_s": 2.0,
                                                  "timing": "lockstep", "plant": {"seed": 5}}))
    return run_hil(scenario, f"uds:{out / 'bus.sock'}", out / "run").mcap


def _recorded_torque_payloads(path):
    frames = [m.data for m in read_run(path).messages["/can/frames"]]
    return [bytes.fromhex(f["data"]) for f in frames if f["id"] == frame_id("TorqueCommand")]


def test_replay_of_a_lockstep_run_matches_every_torque_command(hil_mcap):
    result = replay_run(hil_mcap)
    recorded = _recorded_torque_payloads(hil_mcap)
    assert result.matched and result.complete_file
    assert result.recorded == result.replayed == result.compared == len(recorded) == 250  # 2 s at 8 ms
    assert (result.mismatches, result.corrupted_recorded, result.not_recorded) == (0, 0, 0)
    assert result.first_mismatch is None


@pytest.mark.parametrize(("controller", "settings"), [(None, {"learning_rate": 0.06}), ("float", {})])
def test_a_different_controller_reports_mismatches(hil_mcap, controller, settings):
    result = replay_run(hil_mcap, controller, settings)
    assert not result.matched and result.mismatches > 0 and result.compared == 250
    first = result.first_mismatch
    recorded = {Decoder(0, ("TorqueCommand",)).decode(_frame(p)).signals["sample_counter"]: p
                for p in _recorded_torque_payloads(hil_mcap)}
    assert first.recorded_hex == recorded[first.sample].hex() != first.replayed_hex
    assert first.recorded_signals["sample_counter"] == first.replayed_signals["sample_counter"] == first.sample
    assert first.sample < 10  # the first learning step already differs


def _frame(payload):
    return can.Message(arbitration_id=frame_id("TorqueCommand"), data=payload, is_extended_id=False)


def test_a_truncated_file_replays_what_it_holds(hil_mcap, tmp_path):
    data = hil_mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    for fraction in (0.5, 0.4, 0.3, 0.2, 0.1):  # decoded topics follow the raw frames: cut inside the frames
        cut.write_bytes(data[: int(len(data) * fraction)])
        if 0 < len(_recorded_torque_payloads(cut)) < 250:
            break
    result = replay_run(cut)
    assert result.matched and not result.complete_file
    assert 0 < result.compared == result.recorded == len(_recorded_torque_payloads(cut)) < 250
    assert result.replayed - result.compared == result.not_recorded <= 1


def test_a_sim_mcap_is_refused(tmp_path):
    path = write_sim_log(simulate(SimSettings(reference="step:0.5", duration_s=0.1)), tmp_path / "sim.mcap")
    with pytest.raises(ValueError, match="run_config"):
        replay_run(path)


def test_settings_are_typed_like_the_config_fields():
    assert parse_settings(["learning_rate=0.1", "learning_enabled=false", "weight_seed=3", "velocity_weight=2s/T"]) \
        == {"learning_rate": 0.1, "learning_enabled": False, "weight_seed": 3, "velocity_weight": "2s/T"}
    for bad in ("learning_rate", "nope=1", "learning_enabled=maybe"):
        with pytest.raises(ValueError):
            parse_settings([bad])
