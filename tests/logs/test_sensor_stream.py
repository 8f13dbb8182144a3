"""``hil.logs.sensor_stream`` and ``flexlink accuracy --capture``: a run's recorded sensor stream is what its
controller saw (the fixed twin through it gives the recorded torque commands), and fixed vs float on it is
reported in LSB and N*m, for deploy runs of both profiles and a HIL run."""

from __future__ import annotations

import json

import numpy as np

from firmware_model.fixed_controller import FixedController
from hil.cli import main
from hil.logs.mcap_log import read_run
from hil.logs.sensor_stream import sensor_stream
from hil.studies.accuracy_capture import capture_comparison
from hil.studies.accuracy_compare import OPEN_LOOP_TOLERANCE_LSB


def _recorded_torques_q15(mcap):
    return [round(m.data["torque_q15"] * 32768) for m in read_run(mcap).messages["/can/TorqueCommand"]]


def _replayed_torques_q15(stream):
    twin = FixedController(stream.config, stream.weights.copy())
    torques = []
    for name, args in stream.calls:
        result = getattr(twin, name)(*args)
        if name == "step":
            torques.append(result.torque_q15)
    return torques


def test_the_stream_of_a_deploy_run_is_what_its_controller_saw(deploy_mcap):
    _, mcap, summary, _ = deploy_mcap
    stream = sensor_stream(mcap)
    assert stream.kind == "deploy" and stream.controller == "fixed" and stream.replay.matched
    assert stream.steps == summary["steps"] > 50
    assert [name for name, _ in stream.calls if name != "step"][:1] == ["enable"]
    assert _replayed_torques_q15(stream) == _recorded_torques_q15(mcap)


def test_the_stream_of_a_hil_run_is_what_its_controller_saw(hil_mcap):
    stream = sensor_stream(hil_mcap)
    assert stream.kind == "hil" and stream.replay.matched and stream.steps > 100
    assert _replayed_torques_q15(stream) == _recorded_torques_q15(hil_mcap)


def test_fixed_vs_float_on_a_deploy_capture_is_within_the_open_loop_tolerance(deploy_mcap):
    _, mcap, _, _ = deploy_mcap
    stream = sensor_stream(mcap)
    comparison = capture_comparison(stream.config, stream.weights, stream.calls)
    assert comparison.steps == stream.steps and comparison.learning
    assert 1 <= comparison.torque_lsb.max <= OPEN_LOOP_TOLERANCE_LSB and comparison.state_differences == 0
    assert np.isclose(comparison.torque_nm.rms, comparison.torque_lsb.rms * stream.config.torque_limit_nm / 32768)


def test_accuracy_capture_writes_the_report(deploy_mcap, tmp_path, capsys):
    _, mcap, _, _ = deploy_mcap
    assert main(["accuracy", "--capture", str(mcap), "--out", str(tmp_path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    stream = sensor_stream(mcap)
    comparison = capture_comparison(stream.config, stream.weights, stream.calls)
    assert data["kind"] == "deploy" and data["replay_matched"] and data["capture_steps"] == comparison.steps
    assert data["capture_torque_max_error_lsb"] == comparison.torque_lsb.max
    assert data["capture_torque_rms_error_nm"] == comparison.torque_nm.rms
    assert json.loads((tmp_path / "accuracy_capture.json").read_text()) == data
    assert "| on | " in (tmp_path / "accuracy_capture.md").read_text()
    assert (tmp_path / "figures" / "accuracy_capture.png").stat().st_size > 5_000


def test_accuracy_capture_refuses_other_options_and_non_mcap_files(hil_mcap, tmp_path, capsys):
    assert main(["accuracy", "--capture", str(hil_mcap), "--duration-s", "5"]) == 2
    assert "--capture takes only --out, --json besides; given --duration-s" in capsys.readouterr().err
    capture = tmp_path / "rig.log"
    capture.write_text("(1.0) can0 123#00\n")
    assert main(["accuracy", "--capture", str(capture)]) == 2
    assert "not an MCAP" in capsys.readouterr().err
