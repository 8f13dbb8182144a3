"""``hil.logs.replay``: a lock-step run (also one with parameter commands) replays bit for bit; a changed controller
does not; truncated and non-HIL files."""

import can
import pytest

from hil.can.contract import AckRequest
from hil.can.protocol import Decoder, frame_id
from hil.core.settings import SimSettings
from hil.logs.mcap_log import frame_data, logged_frames, read_run
from hil.logs.replay import feed, parse_settings, replay_node, replay_run
from hil.logs.report import metadata_values
from hil.logs.sim_log import write_sim_log
from hil.rig.run import run_hil
from hil.rig.scenario import scenario_from_dict, with_overrides
from hil.studies.simulate import simulate

RETUNED_DURATION_S = 15.0
RETUNED_STEPS = round(RETUNED_DURATION_S / 0.008)
HIL_STEPS = 250  # the 2-s lock-step run of the hil_mcap fixture (conftest.py)


@pytest.fixture(scope="module")
def retuned_mcap(tmp_path_factory):
    """A lock-step run with a learning-rate write before enable, another at 0.8 s and a weight reset at 1.4 s."""
    out = tmp_path_factory.mktemp("retuned")
    # the host follows the lock-step plant through the tap, which may lag it by seconds of plant
    # time on a loaded machine: the run goes on long enough for both timed commands to land
    scenario = scenario_from_dict(with_overrides({
        "name": "retuned", "controller": "fixed", "duration_s": RETUNED_DURATION_S, "timing": "lockstep", "plant": {"seed": 6},
        "parameters": [{"name": "learning_rate", "value": 0.02}, {"name": "learning_rate", "value": 0.2, "at_s": 0.8},
                       {"name": "reset_weights", "at_s": 1.4}], "pass": {"require_converged": False}}))
    result = run_hil(scenario, f"uds:{out / 'bus.sock'}", out / "run")
    assert result.passed, result.summary["failures"]
    assert result.summary["parameters"]["accepted"] == 3
    return result.mcap


def _recorded_torque_payloads(path):
    frames = [m.data for m in read_run(path).messages["/can/frames"]]
    return [frame_data(f) for f in frames if f["id"] == frame_id("TorqueCommand")]


def test_replay_of_a_lockstep_run_matches_every_torque_command(hil_mcap):
    result = replay_run(hil_mcap)
    recorded = _recorded_torque_payloads(hil_mcap)
    assert result.matched and result.complete_file
    assert result.recorded == result.replayed == result.compared == len(recorded) == HIL_STEPS  # 2 s at 8 ms
    assert (result.mismatches, result.corrupted_recorded, result.not_recorded) == (0, 0, 0)
    assert result.first_mismatch is None


@pytest.mark.parametrize(("controller", "settings"), [(None, {"learning_rate": 0.06}), ("float", {})])
def test_a_different_controller_reports_mismatches(hil_mcap, controller, settings):
    result = replay_run(hil_mcap, controller, settings)
    assert not result.matched and result.mismatches > 0 and result.compared == HIL_STEPS
    first = result.first_mismatch
    recorded = {Decoder(0, ("TorqueCommand",)).decode(_frame(p)).signals["sample_counter"]: p
                for p in _recorded_torque_payloads(hil_mcap)}
    assert first.recorded_hex == recorded[first.sample].hex() != first.replayed_hex
    assert first.recorded_signals["sample_counter"] == first.replayed_signals["sample_counter"] == first.sample
    assert first.sample < 10  # the first learning step already differs


def test_replay_of_a_run_with_parameter_commands_matches_torques_and_param_acks(retuned_mcap):
    result = replay_run(retuned_mcap)
    assert result.matched, result.first_mismatch or result.first_ack_mismatch
    assert result.recorded == result.replayed == result.compared == RETUNED_STEPS and result.mismatches == 0
    mode_acks = _mode_acks(retuned_mcap)  # since protocol 3 every ModeCommand is answered too
    assert mode_acks >= 3  # enable, disable + enable around the timed write, ...
    assert result.acks_recorded == result.acks_replayed == result.acks_compared == 3 + mode_acks
    assert (result.ack_mismatches, result.acks_not_recorded, result.first_ack_mismatch) == (0, 0, None)


def test_the_recorded_commands_are_what_makes_the_replay_match(retuned_mcap):
    """Without the ParamCommand frames (the pauses stay) the torques part from the recording after the first pause."""
    run = read_run(retuned_mcap)
    config = metadata_values(run, "run_config")
    param_id = frame_id("ParamCommand")
    frames = [frame for frame, _ in logged_frames(run) if frame.arbitration_id != param_id]
    without = feed(replay_node(config, "fixed", {}), frames)
    recorded = _recorded_torque_payloads(retuned_mcap)
    not_mode = [a for a in without["ParamAck"] if a[1] >> 4 != AckRequest.MODE_COMMAND]
    assert len(without["TorqueCommand"]) == len(recorded) == RETUNED_STEPS and len(not_mode) == 1  # the reset's
    differing = [k for k, (a, b) in enumerate(zip(without["TorqueCommand"], recorded)) if a != b]
    assert differing and differing[0] < 10  # no 0.02 before enable (the recorded config holds the tuned rate): the first learning step differs
    with_rates = feed(replay_node(config, "fixed", {"learning_rate": 0.02}), frames)
    first = next(k for k, (a, b) in enumerate(zip(with_rates["TorqueCommand"], recorded)) if a != b)
    assert round(0.8 / 0.008) < first < RETUNED_STEPS  # the 0.2 written at 0.8 s is missing from there on


def test_a_differing_param_ack_is_a_mismatch(retuned_mcap, tmp_path, monkeypatch):
    import hil.logs.replay as replay

    real = replay.feed

    index = []

    def tampered(node, run):
        answers = real(node, run)
        index.append([i for i, a in enumerate(answers["ParamAck"]) if a[1] >> 4 == AckRequest.PARAM_COMMAND][1])
        answers["ParamAck"][index[0]] = bytes(8)  # the answer to the second ParamCommand
        return answers

    monkeypatch.setattr(replay, "feed", tampered)
    result = replay_run(retuned_mcap)
    assert not result.matched and result.mismatches == 0 and result.ack_mismatches == 1
    assert result.first_ack_mismatch.index == index[0] and result.first_ack_mismatch.replayed_hex == "00" * 8
    assert result.first_ack_mismatch.recorded_signals["param_value"] == 200_000


def _mode_acks(path):
    return sum(m.data["request"] == AckRequest.MODE_COMMAND for m in read_run(path).messages["/can/ParamAck"])


def _frame(payload):
    return can.Message(arbitration_id=frame_id("TorqueCommand"), data=payload, is_extended_id=False)


def test_a_truncated_file_replays_what_it_holds(hil_mcap, tmp_path):
    data = hil_mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    for fraction in (0.5, 0.4, 0.3, 0.2, 0.1):  # decoded topics follow the raw frames: cut inside the frames
        cut.write_bytes(data[: int(len(data) * fraction)])
        if 0 < len(_recorded_torque_payloads(cut)) < HIL_STEPS:
            break
    result = replay_run(cut)
    assert result.matched and not result.complete_file
    assert 0 < result.compared == result.recorded == len(_recorded_torque_payloads(cut)) < HIL_STEPS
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


def test_a_file_cut_before_what_replay_needs_says_it_is_cut(hil_mcap, tmp_path):
    data = hil_mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    seen = set()
    for size in (4, 100, 2000, *range(4096, 40960, 1024)):
        cut.write_bytes(data[:size])
        try:
            result = replay_run(cut)
        except ValueError as error:
            text = str(error)
            assert text.startswith(f"{cut}: the file is cut (it ends after {size} bytes, without its summary and "
                                   "footer) before its "), text
            seen.add(text.split(" before its ")[1].split(":")[0])
        else:
            assert not result.complete_file and result.matched
    assert seen == {"run_config record", "first TorqueCommand"}


def test_a_file_that_is_no_mcap_is_named_so(tmp_path):
    path = tmp_path / "notes.mcap"
    path.write_text("not a log\n")
    with pytest.raises(ValueError, match="notes.mcap: not an MCAP file"):
        replay_run(path)


def test_replay_of_a_deploy_run_matches_every_torque_command(deploy_mcap):
    """The controller node re-run on a deploy run's recorded drive and gauge stream (odrive estimates, or the
    cia402 master's SDO/SYNC/TPDO exchange) gives the recorded TorqueCommand payloads, byte for byte."""
    profile, mcap, summary, _ = deploy_mcap
    result = replay_run(mcap)
    assert result.complete_file and result.corrupted_recorded == 0
    assert result.compared == result.recorded == summary["steps"] > 50
    assert result.mismatches == 0 and result.not_recorded == 0 and result.matched, result.first_mismatch


def test_replay_of_a_deploy_run_with_another_controller_mismatches(deploy_mcap):
    _, mcap, _, _ = deploy_mcap
    result = replay_run(mcap, controller="float")
    assert not result.matched and result.mismatches >= 10  # float vs fixed: LSBs apart on many samples
