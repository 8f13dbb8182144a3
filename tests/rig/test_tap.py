"""``hil.rig.tap.TapLog``: raw frames logged at once, decoded in order in budgeted slices, the plant's samples from its step log."""

import can

from hil.can.protocol import Decoder, Encoder
from hil.logs.mcap_log import RunLog, read_run
from hil.nodes.step_log import CHUNK_ROWS, StepLog
from hil.rig.tap import TapLog


def _setpoints(n):
    encoder = Encoder(0)
    return [encoder.encode("Setpoint", {"tip_setpoint_counts": k}, timestamp_s=1.7e9 + 0.001 * k) for k in range(n)]


def test_slices_decode_in_bus_order_and_a_zero_budget_still_makes_progress(tmp_path):
    frames = _setpoints(40)
    with RunLog(tmp_path / "t.mcap") as log:
        tap = TapLog(log, Decoder(0))
        for frame in frames:
            tap.add(frame, "rx")
        for _ in range(10):
            tap.decode_pending(0.0)  # at least one frame per call, whatever the budget
        assert len(tap._pending) == 30
        tap.decode_pending()
        assert len(tap._pending) == 0
    run = read_run(tmp_path / "t.mcap")
    assert [m.data["tip_setpoint_counts"] for m in run.messages["/can/Setpoint"]] == list(range(40))
    assert len(run.messages["/can/frames"]) == 40


def test_new_plant_samples_are_logged_once_each(tmp_path):
    steps = StepLog(tmp_path / "plant.steps")
    row = {"wall_s": 1.7e9, "time_s": 0.0, "reference_rad": 0.5, "tip_rad": 0.1, "hub_rad": 0.2, "torque_q15": 7,
           "applied_torque_nm": 0.01, "answered": True, "roundtrip_s": 1e-3, "lateness_s": None, "watchdog": False}
    with RunLog(tmp_path / "t.mcap") as log:
        tap = TapLog(log, Decoder(0), tmp_path / "plant.steps")
        tap.read_new_steps()
        tap.log_steps()  # nothing yet: no empty channel registered
        assert "/plant/truth" not in log.topics
        for k in range(2 * CHUNK_ROWS):
            steps.append(sample=k, **row)
            tap.read_new_steps()
            tap.log_steps(3)  # a few at a time: the rest wait, in order
        steps.close()
        tap.decode_all()
    truth = read_run(tmp_path / "t.mcap").messages["/plant/truth"]
    assert [m.data["sample"] for m in truth] == list(range(2 * CHUNK_ROWS))
    assert truth[0].data["torque_q15"] == 7 and read_run(tmp_path / "t.mcap").messages["/timing"][0].data["lateness_s"] is None


def test_a_frame_that_is_not_flexlink_is_logged_raw_only(tmp_path):
    with RunLog(tmp_path / "t.mcap") as log:
        tap = TapLog(log, Decoder(0))
        tap.add(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False), "rx")
        tap.decode_all()
    run = read_run(tmp_path / "t.mcap")
    assert len(run.messages["/can/frames"]) == 1 and not any(t.startswith("/can/") and t != "/can/frames" for t in run.messages)


def test_the_controller_state_of_each_answered_sample_is_followed(tmp_path):
    from firmware_model.interface import ControllerState
    from hil.rig.summary import states_per_sample

    encoder = Encoder(0)
    states = [ControllerState.RUN] * 3 + [ControllerState.FAULT] * 2
    frames = [encoder.encode("TorqueCommand", {"controller_state": int(state), "sample_counter": (65534 + k) % 65536},
                             timestamp_s=1.7e9 + 0.008 * k) for k, state in enumerate(states)]
    with RunLog(tmp_path / "t.mcap") as log:
        tap = TapLog(log, Decoder(0))
        for frame in frames:
            tap.add(frame, "rx")
        tap.decode_all()
    assert tap.states.changes == [(65534, ControllerState.RUN), (65537, ControllerState.FAULT)]  # unwrapped past 65535
    per_sample = states_per_sample(tap.states.changes, [65533, 65534, 65536, 65537, 65540])
    run, fault = ControllerState.RUN, ControllerState.FAULT
    assert per_sample.tolist() == [-1, run, run, fault, fault]
