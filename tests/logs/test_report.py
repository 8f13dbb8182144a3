"""``hil.logs.report``: metrics, counters and timing against independent computations from the MCAP; truncated and sim files."""

import dataclasses
import os

import numpy as np
import pytest

from flexsim.analysis import system_frequencies_hz
from flexsim.params import BeamParams
from hil.can.protocol import frame_id
from hil.core.jsonvalue import to_json_value
from hil.core.metrics import VerdictBasis, run_metrics
from hil.core.settings import SimSettings
from hil.logs.mcap_log import read_run
from hil.logs import report as report_module
from hil.logs.report import (
    SOURCE_FRAMES,
    SOURCE_SIM,
    SOURCE_TRUTH,
    FigureWorker,
    ReportFigures,
    build_report,
    metadata_values,
    write_report,
)
from hil.logs.sim_log import write_sim_log
from hil.studies.simulate import simulate


@pytest.fixture(scope="module")
def truncated_mcap(hil_mcap, tmp_path_factory):
    """The run cut before its first ``/plant/truth`` batch, holding part of the samples as CAN frames."""
    data = hil_mcap.read_bytes()
    path = tmp_path_factory.mktemp("cut") / "cut.mcap"
    samples = len(_truth_columns(hil_mcap)["time_s"])
    for fraction in (0.5, 0.6, 0.7, 0.8, 0.4, 0.3, 0.2):
        path.write_bytes(data[: int(len(data) * fraction)])
        report = build_report(path)
        if report.trajectory_source == SOURCE_FRAMES and 0.3 * samples < len(report.trajectory.time_s) < samples:
            return path
    pytest.fail("no cut of the run falls inside its frames before its first truth batch")


def _truth_columns(path):
    rows = [m.data for m in read_run(path).messages["/plant/truth"]]
    return {key: np.array([r[key] for r in rows], dtype=float)
            for key in ("time_s", "tip_rad", "reference_rad", "applied_torque_nm")}


def test_metrics_equal_run_metrics_recomputed_from_the_truth_messages(hil_mcap):
    report = build_report(hil_mcap)
    t = _truth_columns(hil_mcap)
    basis = VerdictBasis(float(system_frequencies_hz(BeamParams(length_m=0.4), 1)[0]), 2.0)  # the default plant
    expected = run_metrics(t["time_s"], t["tip_rad"], t["reference_rad"], t["applied_torque_nm"], basis).as_dict()
    assert report.trajectory_source == SOURCE_TRUTH and report.complete
    assert report.metrics["first_mode_hz"] == pytest.approx(basis.first_mode_hz, rel=1e-12)  # model vs characteristic eq.
    assert report.metrics | {"first_mode_hz": basis.first_mode_hz} == to_json_value(expected)
    assert len(report.metrics["steps"]) == 4  # square:0.5:1 over 2 s: a step every 0.5 s
    assert report.metrics == metadata_values(read_run(hil_mcap), "summary")["metrics"]


def test_counters_equal_the_summary_and_the_raw_frames(hil_mcap):
    report = build_report(hil_mcap)
    run = read_run(hil_mcap)
    summary = metadata_values(run, "summary")
    frames = [m.data for m in run.messages["/can/frames"]]
    assert report.frames["tap"]["received"] == summary["tap_frames"] == len(frames)
    assert report.frames["tap"]["bad_crc"] == summary["faults_detected"]["bad_crc_frames"]
    assert report.frames["nodes"] == summary["frames"]
    torque_frames = sum(f["id"] == frame_id("TorqueCommand") for f in frames)
    assert report.frames["per_message"]["TorqueCommand"] == torque_frames == len(_truth_columns(hil_mcap)["time_s"])
    assert report.controller["final_state"] == summary["controller_state"]
    assert [t["state"] for t in report.controller["transitions"]][:2] == ["INIT", "RUN"]


def test_timing_samples_are_the_recorded_ones(hil_mcap):
    report = build_report(hil_mcap)
    rows = [m.data for m in read_run(hil_mcap).messages["/timing"]]
    assert report.timing["roundtrip_s"].tolist() == [r["roundtrip_s"] for r in rows if r["roundtrip_s"] is not None]
    assert len(report.timing["roundtrip_s"]) > 100


def test_a_cut_file_still_yields_a_report_from_its_frames(hil_mcap, truncated_mcap, tmp_path):
    report = build_report(truncated_mcap)
    full = _truth_columns(hil_mcap)
    n = len(report.trajectory.time_s)
    assert not report.complete and report.summary is None and report.trajectory_source == SOURCE_FRAMES
    assert 50 < n < len(full["time_s"])
    tip = np.array(report.trajectory.tip_rad)
    assert np.max(np.abs(tip - full["tip_rad"][:n])) <= 0.5e-6 + 1e-12  # 1e-6 rad wire resolution
    answered = n - 1  # the last sample's answer may lie beyond the cut: it is held, not compared
    assert np.array_equal(report.trajectory.applied_torque_nm[:answered], full["applied_torque_nm"][:answered])
    assert np.allclose(report.trajectory.reference_rad, full["reference_rad"][:n], atol=2e-4)  # encoder counts
    assert report.metrics is not None and report.metrics["peak_torque_nm"] > 0.0
    assert len(report.timing["roundtrip_s"]) and "lateness_s" not in report.timing
    files = write_report(report, tmp_path)
    text = files["report"].read_text()
    assert "truncated" in text and SOURCE_FRAMES in text
    assert files["loop"].stat().st_size > 1000 and files["timing"].stat().st_size > 1000


def test_a_sim_mcap_is_reported_with_the_simulation_metrics(tmp_path):
    result = simulate(SimSettings(controller="float", reference="square:0.5:1", duration_s=1.5))
    report = build_report(write_sim_log(result, tmp_path / "sim.mcap"))
    assert report.kind == "sim" and report.trajectory_source == SOURCE_SIM
    assert report.metrics == to_json_value(result.metrics.as_dict())
    files = write_report(report, tmp_path / "out")
    assert set(files) == {"report", "loop"}
    assert f"{report.metrics['rms_error_rad']:.4g}" in files["report"].read_text()


def test_the_timing_figure_drawn_in_a_forked_child_is_the_one_drawn_here(hil_mcap, tmp_path, monkeypatch):
    """``write_report`` draws the timing figure in a child beside the loop figure: the same bytes as drawn in
    this process (where forking is not safe), the same Markdown."""
    report = build_report(hil_mcap)
    forked = write_report(report, tmp_path / "forked")
    monkeypatch.setattr(report_module, "can_fork", lambda: False)
    here = write_report(report, tmp_path / "here")
    assert set(forked) == set(here) == {"report", "loop", "timing"}
    for role in forked:
        assert forked[role].read_bytes() == here[role].read_bytes(), role
    assert forked["timing"].stat().st_size > 1000


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no os.fork here")
def test_a_figure_worker_draws_the_bytes_drawn_here_and_figures_not_the_reports_are_drawn_again(hil_mcap, tmp_path):
    """``hil run``'s figures drawn by a child forked before the run (matplotlib imported and warmed up there): the
    same PNG bytes as drawn in this process; when the child was handed figures that are not the report's (one
    sample differs), the report draws its own over them."""
    report = build_report(hil_mcap)
    here = write_report(report, tmp_path / "here")
    with FigureWorker() as worker:
        drawn = write_report(report, tmp_path / "worker", worker)
        assert worker.drew(ReportFigures.of(report, tmp_path / "worker"))
    assert set(drawn) == set(here) == {"report", "loop", "timing"}
    for role in here:
        assert drawn[role].read_bytes() == here[role].read_bytes(), role
    other = ReportFigures.of(report, tmp_path / "other")
    tip_rad = np.array(other.trajectory.tip_rad, dtype=float)
    tip_rad[-1] += 0.5
    other.trajectory = dataclasses.replace(other.trajectory, tip_rad=tip_rad)
    assert not other.same_as(ReportFigures.of(report, tmp_path / "other"))
    with FigureWorker() as worker:
        worker.draw(other)
        files = write_report(report, tmp_path / "other", worker)
        assert not worker.drew(ReportFigures.of(report, tmp_path / "other"))
    assert files["loop"].read_bytes() == here["loop"].read_bytes()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no os.fork here")
def test_a_figure_worker_handed_nothing_ends_when_closed():
    worker = FigureWorker()
    child = worker._child
    assert child is not None and child.poll() is None
    worker.close()
    assert child.poll() is not None
    assert not worker.drew(None)
