"""``flexlink report`` on a deploy run's MCAP (``hil.logs.deploy_report`` and the deploy section of
``hil.logs.report``): kind "deploy", the trajectory from the decoded drive topics, the plot, the verdict — a
run that ran its duration passes, a limit breach fails on exactly the criteria it broke — and no drive frame
counted foreign."""

from __future__ import annotations

import json

import numpy as np
import pytest

from firmware_model.c_params import config_from_dict
from hil.cli import main
from hil.logs.drive_log import drive_topics
from hil.logs.mcap_log import frame_of, read_run
from hil.logs.report import build_report, metadata_values, write_report


def test_a_deploy_run_is_reported_as_one_with_its_plot(deploy_mcap, tmp_path):
    profile, mcap, summary, _ = deploy_mcap
    assert summary["stopped_by"] == "duration" and summary["drive_faults"] == 0, summary
    report = build_report(mcap)
    assert report.kind == "deploy" and report.complete
    files = write_report(report, tmp_path)
    assert files["loop"].stat().st_size > 10_000
    markdown = files["report"].read_text()
    assert "- kind: deploy" in markdown and "- run: PASSED" in markdown and "![tip, hub and torque]" in markdown
    assert report.verdict["passed"] and all(c["passed"] for c in report.verdict["criteria"])


def test_the_trajectory_is_the_decoded_drive_topics(deploy_mcap):
    profile, mcap, _, _ = deploy_mcap
    run = read_run(mcap)
    report = build_report(mcap)
    config = config_from_dict(metadata_values(run, "run_config")["controller_config"])
    feedback = run.messages["/drive/feedback"]
    assert np.array_equal(report.trajectory.array("hub_rad"), [m.data["hub_rad"] for m in feedback])
    start_ns = run.messages["/can/frames"][0].log_time_ns
    assert report.trajectory.array("time_s") == pytest.approx([(m.log_time_ns - start_ns) * 1e-9 for m in feedback])
    setpoints = [m for m in run.messages["/can/Setpoint"] if m.data["direction"] == "tx"]  # the host's own
    commands = run.messages["/drive/command"]
    index = len(feedback) // 2  # a sample mid-run: the last Setpoint and drive command before it, held
    at_ns = feedback[index].log_time_ns
    expected_reference = [m for m in setpoints if m.log_time_ns <= at_ns][-1].data["tip_setpoint_counts"]
    assert report.trajectory.reference_rad[index] == pytest.approx(expected_reference * config.rad_per_count)
    assert report.trajectory.applied_torque_nm[index] == [m for m in commands if m.log_time_ns <= at_ns][-1].data["torque_nm"]
    tip = report.trajectory.array("tip_rad")
    assert np.isfinite(tip).mean() > 0.7  # samples paired with their GaugeFrame
    assert report.metrics is not None and report.metrics["rms_error_rad"] > 0


def test_the_tip_estimate_is_the_controllers_formula_on_the_paired_gauge_frame(deploy_mcap):
    _, mcap, _, _ = deploy_mcap
    run = read_run(mcap)
    config = config_from_dict(metadata_values(run, "run_config")["controller_config"])
    report = build_report(mcap)
    feedback = run.messages["/drive/feedback"]
    gauges = run.messages["/can/GaugeFrame"]
    index = len(feedback) // 2
    trigger, at_ns = feedback[index].data["trigger"] % 256, feedback[index].log_time_ns
    frame = min((m for m in gauges if m.data["sync_counter"] == trigger), key=lambda m: abs(m.log_time_ns - at_ns))
    expected = feedback[index].data["hub_rad"] + config.tip_gain_rad_per_count[0] * (
        frame.data["strain_adc_0"] - config.strain_offset_counts[0])
    assert report.trajectory.tip_rad[index] == pytest.approx(expected, abs=1e-12)


def test_no_drive_frame_is_counted_foreign(deploy_mcap):
    _, mcap, _, _ = deploy_mcap
    run = read_run(mcap)
    topics = drive_topics(metadata_values(run, "run_config"))
    owned = sum(topics.owns(frame_of(m.data)) for m in run.messages["/can/frames"])
    tap = build_report(mcap).frames["tap"]
    assert tap["foreign"] == 0 and tap["drive_frames"] == owned > 400
    assert tap["received"] + tap["drive_frames"] == len(run.messages["/can/frames"])


def test_a_limit_breach_fails_the_run_on_the_criteria_it_broke(breach_mcap, capsys):
    mcap, summary = breach_mcap
    assert summary["stopped_by"].startswith("limit: hub angle")
    report = build_report(mcap)
    failed = {c["name"] for c in report.verdict["criteria"] if not c["passed"]}
    assert not report.verdict["passed"]
    assert failed == {"ran its duration", "|hub angle| within the limit [rad]"}
    peak = next(c for c in report.verdict["criteria"] if c["name"].startswith("|hub angle|"))["measured"]
    assert peak == pytest.approx(float(summary["stopped_by"].split()[3].lstrip("-")), abs=1e-3)
    assert main(["report", str(mcap), "--out", str(mcap.parent / "report")]) == 0
    assert "run: FAILED: ran its duration; |hub angle| within the limit [rad]" in capsys.readouterr().out


def test_a_drive_fault_fails_the_run_on_the_drive_fault(fault_mcap):
    mcap, summary = fault_mcap
    assert summary["stopped_by"].startswith("drive fault: EMCY"), summary
    report = build_report(mcap)
    failed = {c["name"] for c in report.verdict["criteria"] if not c["passed"]}
    assert failed == {"ran its duration", "no drive fault"}
    drive = next(c for c in report.verdict["criteria"] if c["name"] == "no drive fault")["measured"]
    assert drive["summary"].startswith("EMCY") and drive["fault reports"] == 1  # the drive's one EMCY
    assert report.frames["per_message"]["/cia402/EMCY"] >= 1


def test_report_json_of_a_deploy_run(deploy_mcap, capsys, tmp_path):
    _, mcap, _, _ = deploy_mcap
    assert main(["report", str(mcap), "--json", "--out", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert data["kind"] == "deploy" and data["verdict"]["passed"] and "loop" in data["files"]
    assert data["run_config"]["drive"]["profile"] in ("odrive", "cia402")


def test_the_round_trip_is_feedback_to_the_next_drive_command(deploy_mcap):
    _, mcap, summary, _ = deploy_mcap
    run = read_run(mcap)
    feedback = [m.log_time_ns for m in run.messages["/drive/feedback"]]
    commands = [m.log_time_ns for m in run.messages["/drive/command"]]
    expected = []
    for at_ns, next_ns in zip(feedback, [*feedback[1:], float("inf")]):
        answer = next((t for t in commands if t >= at_ns), None)
        if answer is not None and answer < next_ns:
            expected.append((answer - at_ns) * 1e-9)
    report = build_report(mcap)
    assert report.timing["roundtrip_s"] == pytest.approx(expected, abs=1e-9)
    assert len(expected) >= summary["steps"] * 0.9 and min(expected) >= 0


def test_a_killed_deploy_runs_file_is_reported_from_its_raw_frames(deploy_mcap, tmp_path):
    """The tap decodes in the bus's quiet moments, so a file cut short holds raw frames whose decoded topics were
    not written yet: the report decodes the raw frames itself."""
    _, mcap, _, _ = deploy_mcap
    data = mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) * 2 // 3])
    report = build_report(cut)
    raw_feedback = sum(1 for m in read_run(cut).messages["/can/frames"]
                       if m.data["id"] in (0x184, 0x089) and m.data["direction"] == "rx")  # TPDO1 / estimates of node 4
    assert not report.complete and report.kind == "deploy"
    assert len(report.trajectory.time_s) == raw_feedback > 20
    assert {c["name"] for c in report.verdict["criteria"] if not c["passed"]} >= {"log complete"}
