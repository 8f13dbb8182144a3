"""The report of one run, built from its MCAP file alone (``flexlink report``).

``build_report(path)`` reads a HIL run (``hil.rig.run``: ``/can/*``, ``/plant/truth``, ``/timing``,
metadata ``run_config`` and ``summary``) or a simulation run (``hil.logs.sim_log``: ``/plant/truth``, ``/sim/*``) and
gathers:

- the closed-loop trajectory and its ``hil.core.metrics.run_metrics`` (tip vs reference, torque);
- timing samples: plant lateness and sensor -> torque round trip;
- frame counts per message, the bus tap's counters recomputed from ``/can/frames`` with a fresh
  ``hil.can.protocol.Decoder`` (what the orchestrator's tap counted), and the nodes' counters
  from the summary;
- the controller's state transitions, fault codes and last telemetry;
- the run configuration and summary records.

The file is streamed (``hil.logs.digest``): no message is kept, so an hour's log needs tens of MB.
The orchestrator logs ``/plant/truth`` and ``/timing`` in batches during the run, so a killed
run's file holds all but its last batch. A file without them (a deploy run against a real drive,
a file cut before the first batch) is read a second time: the trajectory rebuilt from the CAN
frames — PlantTruthAngles (tip and hub, 1e-6 rad), Setpoint (reference, quantised to encoder
counts) and TorqueCommand (the commanded torque, held over samples without a recorded answer) —
and the round trip measured on the tap's timestamps (SensorFrame -> TorqueCommand of the same
sample); lateness is not available. The report says which source it used.

``write_report(report, out_dir)`` writes ``<stem>.report.md``, ``<stem>.loop.png`` (tip, hub,
torque) and, for HIL runs with timing samples, ``<stem>.timing.png``.
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
import pickle
import struct
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.interface import ControllerState, FaultCode
from hil.can.transport.lifeline import tie_to_parent
from hil.core.forked import Forked, can_fork
from hil.core.jsonvalue import json_or_text, to_json_value
from hil.core.metrics import VerdictBasis, run_metrics
from hil.core.plots import plot_run, pyplot
from hil.core.trajectory import Trajectory
from hil.logs.deploy_config import DEPLOY_KIND
from hil.logs.deploy_report import deploy_roundtrips_s, deploy_trajectory, deploy_verdict
from hil.logs.digest import TIMING_KEYS, TRUTH_COLUMNS, RunDigest, digest_run, frame_fallback
from hil.logs.mcap_log import RunData
from hil.nodes.timing import percentiles

SOURCE_TRUTH = "plant truth (/plant/truth)"
SOURCE_FRAMES = "CAN frames (PlantTruthAngles, Setpoint, TorqueCommand; file has no /plant/truth)"
SOURCE_SIM = "simulation (/plant/truth, /sim/controller)"
SOURCE_DEPLOY = ("the drive's frames decoded as /drive/feedback (hub) and /drive/command (torque to the drive), the "
                 "host's Setpoint (reference); tip estimated from hub + strain (GaugeFrame) as the controller does")
SOURCE_DEPLOY_TIP = "the controller's tip estimate (hub + strain gauges): a real drive has no tip truth"
TIMING_DEPLOY = "tap timestamps: drive feedback (/drive/feedback) -> the next torque command to the drive (/drive/command)"
TIMING_FROM_FRAMES = "tap timestamps SensorFrame -> TorqueCommand (file has no /timing)"


@dataclass
class RunReport:
    """What ``build_report`` found in one MCAP file (see the module docstring)."""

    mcap: Path
    kind: str
    complete: bool
    trajectory: Trajectory
    trajectory_source: str
    metrics: dict[str, Any] | None
    metrics_note: str | None
    timing: dict[str, np.ndarray] = field(default_factory=dict)
    timing_source: str | None = None
    frames: dict[str, Any] = field(default_factory=dict)
    controller: dict[str, Any] = field(default_factory=dict)
    run_config: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] | None = None
    verdict: dict[str, Any] | None = None
    """A deploy run's verdict (``hil.logs.deploy_report.deploy_verdict``); None for HIL and sim runs."""

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: everything but the raw samples (timing as percentiles and counts)."""
        return to_json_value({
            "mcap": str(self.mcap), "kind": self.kind, "complete": self.complete,
            "samples": len(self.trajectory.time_s), "trajectory_source": self.trajectory_source,
            "metrics": self.metrics, "metrics_note": self.metrics_note,
            "timing": {key: {"count": len(values), **percentiles(values)} for key, values in self.timing.items()},
            "timing_source": self.timing_source, "frames": self.frames, "controller": self.controller,
            "run_config": self.run_config, "summary": self.summary, "verdict": self.verdict,
        })


def build_report(path: str | Path, digest: RunDigest | None = None) -> RunReport:
    """Read ``path`` (HIL or sim MCAP, finalised or truncated) into a ``RunReport``, streaming it
    (``hil.logs.digest``: no message is kept, an hour's log is read in tens of MB).

    digest: the file's digest gathered while it was written (``hil.logs.digest.LiveDigest``, equal to what the
    pass over the file gathers): the file is not read again (``hil run``'s report at the end of its run).
    ``ValueError`` when the file holds no record at all (not an MCAP file, or cut inside its header).
    """
    path = Path(path)
    run = digest_run(path) if digest is None else digest
    if run.empty:
        raise ValueError(f"{path} holds no MCAP record (not an MCAP file, or cut before its first record)")
    return {"sim": _sim_report, DEPLOY_KIND: _deploy_report}.get(run.kind, _hil_report)(run)


def metadata_values(run: RunData, name: str) -> dict[str, Any] | None:
    """Metadata record ``name`` with its JSON-text values parsed (plain strings kept), or None."""
    record = run.metadata.get(name)
    if record is None:
        return None
    return {key: json_or_text(value) for key, value in record.items()}


# -- HIL runs ---------------------------------------------------------------------------------
def _hil_report(run: RunDigest) -> RunReport:
    run_config = run.metadata.get("run_config") or {}
    summary = run.metadata.get("summary")
    fallback = None
    if len(run.truth["time_s"]) == 0 or run.timing is None:
        fallback = frame_fallback(run.path, run_config)
    if len(run.truth["time_s"]):
        trajectory, source = _trajectory(run.truth), SOURCE_TRUTH
    else:
        trajectory, source = _trajectory(fallback[0]), SOURCE_FRAMES
    metrics, note = score(trajectory, run_config.get("verdict_basis"))
    if run.timing is not None:
        timing, timing_source = run.timing, "plant node (/timing)"
    else:
        timing, timing_source = {"roundtrip_s": fallback[1]}, TIMING_FROM_FRAMES
    return RunReport(
        mcap=run.path, kind="hil", complete=run.complete, trajectory=trajectory, trajectory_source=source,
        metrics=metrics, metrics_note=note, timing=timing, timing_source=timing_source,
        frames=_frame_counts(run, summary), controller=_hil_controller(run, summary),
        run_config=run_config, summary=summary,
    )


def _trajectory(columns: Mapping[str, np.ndarray]) -> Trajectory:
    """A report's trajectory: the ``TRUTH_COLUMNS`` as arrays (one row per sample)."""
    return Trajectory(**{name: columns[name] for name in TRUTH_COLUMNS})


def _frame_counts(run: RunDigest, summary: Mapping[str, Any] | None) -> dict[str, Any]:
    """Per-message counts, the tap's counters recomputed from /can/frames, the nodes' from the summary."""
    summary = summary or {}
    return {"per_message": run.per_message, "tap": run.tap_counters, "nodes": summary.get("frames"),
            "summary_tap_frames": summary.get("tap_frames"),
            "summary_bad_crc_frames": (summary.get("faults_detected") or {}).get("bad_crc_frames")}


def _hil_controller(run: RunDigest, summary: Mapping[str, Any] | None) -> dict[str, Any]:
    return {
        "transitions": _transitions(run.states),
        "fault_frames": {enum_name(FaultCode, code): count for code, count in run.faults.items()},
        "weight_checksum": run.last_status.get("weight_checksum"),
        "torque_saturation_count": run.last_status.get("torque_saturation_count"),
        "arithmetic_saturation_count": run.last_timing.get("arithmetic_saturation_count"),
        "step_time_s": percentiles(run.step_time_s),
        "final_state": (summary or {}).get("controller_state"),
        "final_fault": (summary or {}).get("controller_fault"),
        "faults_detected": (summary or {}).get("faults_detected"),
    }


def enum_name(enum: type[IntEnum], value: float) -> str:
    """The member name of ``value``, or ``UNKNOWN(value)`` for a value off the bus that names none (never raises)."""
    try:
        return enum(int(value)).name
    except ValueError:
        return f"UNKNOWN({int(value)})"


def _transitions(events: Sequence[tuple[float, int]]) -> list[dict[str, Any]]:
    """The state changes in time-ordered ``(t_s, state)`` events."""
    changes: list[dict[str, Any]] = []
    for t_s, state in events:
        name = enum_name(ControllerState, state)
        if not changes or changes[-1]["state"] != name:
            changes.append({"t_s": t_s, "state": name})
    return changes


# -- deploy runs -----------------------------------------------------------------------------
def _deploy_report(run: RunDigest) -> RunReport:
    run_config = run.metadata.get("run_config") or {}
    summary = run.metadata.get("summary")
    columns = deploy_trajectory(run, run_config)
    trajectory = _trajectory(columns)
    paired = np.isfinite(columns["tip_rad"])  # samples without their GaugeFrame had no step either
    metrics, note = score(_trajectory({k: v[paired] for k, v in columns.items()}), run_config.get("verdict_basis"))
    if metrics is not None:
        metrics["output"] = SOURCE_DEPLOY_TIP
    return RunReport(
        mcap=run.path, kind=DEPLOY_KIND, complete=run.complete, trajectory=trajectory, trajectory_source=SOURCE_DEPLOY,
        metrics=metrics, metrics_note=note, timing={"roundtrip_s": deploy_roundtrips_s(run)},
        timing_source=TIMING_DEPLOY, frames=_frame_counts(run, summary),
        controller=_hil_controller(run, summary), run_config=run_config, summary=summary,
        verdict=deploy_verdict(run, run_config, summary, columns),
    )


# -- simulation runs --------------------------------------------------------------------------
def _sim_report(run: RunDigest) -> RunReport:
    trajectory = _trajectory(run.truth)
    metrics, note = score(trajectory, run.metadata.get("verdict_basis"))
    run_config = {name: run.metadata.get(name) for name in ("sim_settings", "controller_config")}
    return RunReport(mcap=run.path, kind="sim", complete=run.complete, trajectory=trajectory,
                     trajectory_source=SOURCE_SIM, metrics=metrics, metrics_note=note,
                     controller={"transitions": _transitions(run.sim_states)},
                     run_config={k: v for k, v in run_config.items() if v}, summary=run.metadata.get("metrics"))


# -- shared -----------------------------------------------------------------------------------
def score(trajectory: Trajectory, basis: Mapping[str, Any] | None) -> tuple[dict[str, Any] | None, str | None]:
    """``run_metrics`` of the trajectory as a dict, or None and the reason it cannot be scored.

    basis: the logged ``VerdictBasis`` fields (first_mode_hz, torque_limit_nm); without them the
    verdict's dwell and chatter limit are unknown and the run is not scored.
    """
    if basis is None:
        return None, "the log records no verdict basis (first-mode frequency, torque limit)"
    try:
        result = run_metrics(trajectory.array("time_s"), trajectory.array("tip_rad"),
                             trajectory.array("reference_rad"), trajectory.array("applied_torque_nm"),
                             VerdictBasis(float(basis["first_mode_hz"]), float(basis["torque_limit_nm"])))
    except (ValueError, KeyError, TypeError) as error:
        return None, str(error)
    return to_json_value(result.as_dict()), None


def write_report(report: RunReport, out_dir: str | Path, worker: FigureWorker | None = None) -> dict[str, Path]:
    """Write the Markdown report and its PNGs into ``out_dir``; returns the paths by role.

    The figures (``ReportFigures``): drawn by ``worker`` (handed them here unless it was earlier) while this writes
    the Markdown, when what it drew is this report's (the same title, paths and samples: compared here); else
    drawn here (``ReportFigures.draw``: the timing figure in a forked child beside the loop figure)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = ReportFigures.of(report, out_dir)
    if worker is not None:
        worker.draw(figures)  # nothing when it was handed them (or others) already
    files = figures.files()
    markdown = out_dir / f"{report.mcap.stem}.report.md"
    markdown.write_text(report_markdown(report, {role: p.name for role, p in files.items()}))
    if worker is None or not worker.drew(figures):
        figures.draw()
    return {"report": markdown, **files}


@dataclass(eq=False)
class ReportFigures:
    """A report's figures, what they show and where they go: ``<stem>.loop.png`` (the trajectory: tip, hub, torque;
    None without a sample) and ``<stem>.timing.png`` (histograms of the timing samples; None without one)."""

    title: str
    trajectory: Trajectory
    timing: dict[str, np.ndarray]
    loop_path: Path | None
    timing_path: Path | None

    @classmethod
    def of(cls, report: RunReport, out_dir: str | Path) -> ReportFigures:
        """The figures of ``report`` in ``out_dir``."""
        out_dir, stem = Path(out_dir), report.mcap.stem
        has_timing = any(len(values) for values in report.timing.values())
        return cls(_title(report), report.trajectory, dict(report.timing),
                   out_dir / f"{stem}.loop.png" if len(report.trajectory.time_s) >= 1 else None,
                   out_dir / f"{stem}.timing.png" if has_timing else None)

    def files(self) -> dict[str, Path]:
        """The figures' paths by role (``loop``, ``timing``), those drawn."""
        return {role: path for role, path in (("loop", self.loop_path), ("timing", self.timing_path)) if path is not None}

    def draw(self) -> None:
        """Draw both: the timing figure in a forked child (``hil.core.forked``) while this process draws the loop
        figure, on two cores in half the time (in this process after the loop figure where forking is not safe, or
        when the child failed: the same file either way)."""
        def draw_timing() -> int:
            plot_timing(self.timing, self.timing_path, self.title)
            return 0

        drawing = Forked(draw_timing) if self.timing_path is not None and self.loop_path is not None and can_fork() \
            else None
        if self.loop_path is not None:
            plot_run(self.trajectory, self.loop_path, self.title)
        if self.timing_path is not None and (drawing is None or drawing.wait() != 0):
            draw_timing()

    def same_as(self, other: ReportFigures) -> bool:
        """True when ``other`` draws the same figures (title, paths, every sample: NaN equal to NaN)."""
        def same(a: Any, b: Any) -> bool:
            return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)

        return ((self.title, self.loop_path, self.timing_path) == (other.title, other.loop_path, other.timing_path)
                and self.timing.keys() == other.timing.keys()
                and all(same(self.timing[key], other.timing[key]) for key in self.timing)
                and all(same(getattr(self.trajectory, name), getattr(other.trajectory, name)) for name in PLOTTED))


PLOTTED = ("time_s", "reference_rad", "tip_rad", "hub_rad", "applied_torque_nm")
"""The trajectory columns the loop figure draws (``hil.core.plots.run_figure``)."""
FIGURE_LENGTH = struct.Struct("<Q")
"""The length of the pickled ``ReportFigures`` a ``FigureWorker`` reads first [bytes]."""
FIGURE_PIPE_MAX_BYTES = 1 << 20
"""The pipe to a ``FigureWorker`` is grown to hold its figures up to this (Linux's default ``pipe-max-size``)."""
FIGURE_WORKER_NICE = 5
"""The niceness a ``FigureWorker`` imports matplotlib at (beside a run's nodes); it draws at its parent's."""
FIGURE_WORKER_NAME = "report-figures"
"""A ``FigureWorker``'s process name (``/proc/PID/comm``)."""


class FigureWorker:
    """A child forked ahead of a report (``hil.core.forked``) to draw its figures: while the parent goes on (a HIL
    run) it imports matplotlib and draws a small figure of each kind once (``_warm_up``), then draws the ``ReportFigures`` it is handed
    (``draw``) beside what the parent does next (``hil run``: stopping the nodes, the summary, closing the MCAP).

    The child has a lifeline (``hil.can.transport.lifeline.tie_to_parent``: it dies with the parent) and a session
    of its own (a Ctrl-C at the terminal does not reach it). Where forking is not safe (``hil.core.forked.can_fork``)
    there is no child: ``drew`` is False and ``write_report`` draws the figures itself. ``close`` ends a child that
    was handed nothing (or not waited for)."""

    def __init__(self) -> None:
        self._sent: ReportFigures | None = None
        self._child: Forked | None = None
        self._pipe: int | None = None
        if can_fork():
            read_fd, self._pipe = os.pipe()
            self._child = Forked(functools.partial(_serve_figures, read_fd, os.getpid()))
            os.close(read_fd)

    def draw(self, figures: ReportFigures) -> None:
        """Hand ``figures`` to the child to draw now (the first figures handed only; nothing without a child)."""
        if self._pipe is None or self._sent is not None:
            return
        try:  # a child still importing matplotlib goes on at this process's niceness (where that is allowed)
            os.setpriority(os.PRIO_PROCESS, self._child.pid, os.getpriority(os.PRIO_PROCESS, 0))
        except OSError:
            pass
        payload = pickle.dumps(figures, protocol=pickle.HIGHEST_PROTOCOL)
        try:
            # room for the whole payload where the pipe can grow to it: not waiting until the child reads (it may still
            # be importing matplotlib)
            fcntl.fcntl(self._pipe, fcntl.F_SETPIPE_SZ, min(FIGURE_PIPE_MAX_BYTES, FIGURE_LENGTH.size + len(payload)))
        except (AttributeError, OSError):
            pass
        try:
            with open(self._pipe, "wb", closefd=False) as pipe:
                pipe.write(FIGURE_LENGTH.pack(len(payload)) + payload)
            self._sent = figures
        except OSError:  # the child is gone: the report draws them itself
            pass

    def drew(self, figures: ReportFigures) -> bool:
        """Whether the child drew exactly ``figures`` (``ReportFigures.same_as``) and ended well: waits until it ended."""
        if self._sent is None or self._child is None:
            return False
        return self._child.wait() == 0 and self._sent.same_as(figures)

    def close(self) -> None:
        """End the child if it still runs and close the pipe to it (after ``drew``: nothing left to do)."""
        if self._child is not None and self._child.poll() is None:
            self._child.kill()
            self._child.wait()
        if self._pipe is not None:
            os.close(self._pipe)
            self._pipe = None

    def __enter__(self) -> FigureWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _serve_figures(read_fd: int, parent_pid: int) -> int:
    """A ``FigureWorker``'s child: matplotlib imported and warmed up (``_warm_up``) at ``FIGURE_WORKER_NICE``, then the
    ``ReportFigures`` read from ``read_fd`` drawn at the parent's niceness (none before the pipe ends: nothing)."""
    tie_to_parent(parent_pid, FIGURE_WORKER_NAME)
    sys.setprofile(None)
    niceness = os.nice(0)
    os.nice(FIGURE_WORKER_NICE)
    _warm_up()
    with open(read_fd, "rb") as pipe:
        header = pipe.read(FIGURE_LENGTH.size)
        if len(header) < FIGURE_LENGTH.size:
            return 0
        figures = pickle.loads(pipe.read(FIGURE_LENGTH.unpack(header)[0]))
    try:
        os.setpriority(os.PRIO_PROCESS, 0, niceness)
    except OSError:  # lowering the niceness again needs the privilege: drawn at the worker's
        pass
    figures.draw()
    return 0


def _warm_up() -> None:
    """A small loop figure and a timing figure drawn and thrown away: matplotlib imported, the fonts, mathtext's
    parser (the log axis) and the text layout caches ready before a report's figures (the same bytes after: tested)."""
    samples = np.linspace(0.0, 1.0, 16)
    with tempfile.TemporaryDirectory(prefix="flexlink-figures-") as scratch:
        plot_run(Trajectory(**{name: samples for name in PLOTTED}), Path(scratch) / "loop.png", "warm-up")
        plot_timing({"roundtrip_s": samples + 1e-3}, Path(scratch) / "timing.png", "warm-up")


def plot_timing(timing: Mapping[str, Sequence[float]], path: str | Path, title: str) -> Path:
    """Histograms [ms] of each non-empty timing series (lateness, round trip); writes ``path``."""
    series = {key: values for key, values in timing.items() if len(values)}
    plt = pyplot()
    fig, axes = plt.subplots(1, len(series), figsize=(4.5 * len(series), 3.5), squeeze=False)
    for ax, (key, values) in zip(axes[0], series.items()):
        ax.hist(np.asarray(values) * 1e3, bins=50)
        ax.set_xlabel(f"{key.removesuffix('_s').replace('roundtrip', 'sensor -> torque round trip')} [ms]")
        ax.set_ylabel("samples")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _title(report: RunReport) -> str:
    config = report.run_config
    if report.kind == "sim":
        return f"sim: {(config.get('sim_settings') or {}).get('controller', '?')} controller ({report.mcap.name})"
    if report.kind == DEPLOY_KIND:
        drive = config.get("drive") or {}
        return (f"deploy {drive.get('profile', '?')} node {drive.get('node_id', '?')}: {config.get('controller', '?')} "
                f"controller, tip estimated ({report.mcap.name})")
    return (f"HIL {config.get('scenario', '?')}: {config.get('controller', '?')} controller, "
            f"{config.get('timing', '?')} ({report.mcap.name})")


# -- Markdown ---------------------------------------------------------------------------------
METRIC_ROWS = (("rise_time_s", "rise time [s]"), ("overshoot_pct", "overshoot [%]"),
               ("undershoot_pct", "undershoot [%]"), ("settling_time_s", "settling time [s]"),
               ("steady_state_error_rad", "steady-state error [rad]"), ("rms_error_rad", "RMS error [rad]"),
               ("peak_torque_nm", "peak torque [N*m]"), ("verdict", "verdict"))


def report_markdown(report: RunReport, images: Mapping[str, str]) -> str:
    """The Markdown text of the report; ``images`` maps "loop"/"timing" to PNG file names."""
    sections = [_header(report), _metrics_section(report, images.get("loop"))]
    if report.kind == "hil":
        sections += [_timing_section(report, images.get("timing")), _frames_section(report.frames)]
    if report.kind == DEPLOY_KIND:
        sections += [_timing_section(report, images.get("timing")), _frames_section(report.frames)]
    sections += [_controller_section(report.controller), _config_section(report)]
    return "\n\n".join(sections) + "\n"


def _header(report: RunReport) -> str:
    state = "complete" if report.complete else "**truncated**: no footer, only what its complete chunks hold"
    lines = [f"# Run report: {report.mcap.name}", "", f"- file: `{report.mcap}`, {state}",
             f"- kind: {report.kind}; {len(report.trajectory.time_s)} samples from {report.trajectory_source}"]
    if report.summary is not None and report.kind == "hil":
        verdict = "PASSED (every criterion held)" if report.summary.get("passed") else "FAILED"
        criteria = report.summary.get("criteria") or []
        lines.append(f"- run: {verdict}" + "".join(
            f"\n  - {'pass' if c['passed'] else '**FAIL**'} {c['name']}: {_fmt(c['measured'])} (limit {_fmt(c['limit'])})"
            for c in criteria))
    if report.verdict is not None:
        lines.append(f"- run: {'PASSED (every criterion held)' if report.verdict['passed'] else 'FAILED'}" + "".join(
            f"\n  - {'pass' if c['passed'] else '**FAIL**'} {c['name']}: {_fmt(c['measured'])} (limit {_fmt(c['limit'])})"
            for c in report.verdict["criteria"]))
    return "\n".join(lines)


def _metrics_section(report: RunReport, image: str | None) -> str:
    lines = ["## Closed-loop metrics", ""]
    metrics = report.metrics
    if metrics is None:
        lines.append(f"Not scored: {report.metrics_note}")
    else:
        lines += [f"**{metrics['horizon']}** (hil.core.metrics; docs/verdict.md)", ""]
        lines += ["| metric | value |", "|---|---|"] + [f"| {label} | {_fmt(metrics[key])} |" for key, label in METRIC_ROWS]
        lines += ["", "| step start [s] | step [rad] | rise [s] | overshoot [%] | undershoot [%] | settling [s] "
                  "| dwell p-p [rad] | dwell HF torque RMS [N*m] | settled |",
                  "|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {_fmt(s['start_s'])} | {_fmt(s['step_rad'])} | {_fmt(s['rise_time_s'])} | "
                  f"{_fmt(s['overshoot_pct'])} | {_fmt(s['undershoot_pct'])} | {_fmt(s['settling_time_s'])} | "
                  f"{_fmt(s['dwell_peak_to_peak_rad'])} | {_fmt(s['dwell_torque_hf_rms_nm'])} | {s['reason']} |"
                  for s in metrics["steps"]]
    if image:
        lines += ["", f"![tip, hub and torque]({image})"]
    return "\n".join(lines)


def _timing_section(report: RunReport, image: str | None) -> str:
    lines = ["## Timing", "", f"Source: {report.timing_source}.", "",
             "| series | samples | p50 [ms] | p99 [ms] | max [ms] |", "|---|---|---|---|---|"]
    for key in TIMING_KEYS:
        values = report.timing.get(key)
        if values is None:
            lines.append(f"| {key} | not recorded | | | |")
            continue
        stats = percentiles(values)
        lines.append(f"| {key} | {len(values)} | " + " | ".join(_ms(stats[p]) for p in ("p50", "p99", "max")) + " |")
    if report.summary is not None:
        lines += ["", f"Deadline misses (summary): {_fmt(report.summary.get('deadline_misses'))}"]
    if image:
        lines += ["", f"![timing histograms]({image})"]
    return "\n".join(lines)


def _frames_section(frames: Mapping[str, Any]) -> str:
    tap = frames["tap"]
    lines = ["## Frames", "", "Decoded frames per message (accepted by the tap):", "",
             "| message | frames |", "|---|---|"]
    lines += [f"| {name} | {count} |" for name, count in frames["per_message"].items()]
    lines += ["", "Bus tap counters, recomputed from `/can/frames` "
              f"(summary: tap frames {_fmt(frames['summary_tap_frames'])}, bad CRC {_fmt(frames['summary_bad_crc_frames'])}):",
              "", _counter_table(tap)]
    if frames["nodes"] is not None:
        lines += ["", "Plant + controller node counters (summary):", "", _counter_table(frames["nodes"])]
    return "\n".join(lines)


def _counter_table(counters: Mapping[str, Any]) -> str:
    return "\n".join(["| " + " | ".join(counters) + " |", "|" + "---|" * len(counters),
                      "| " + " | ".join(str(v) for v in counters.values()) + " |"])


def _controller_section(controller: Mapping[str, Any]) -> str:
    lines = ["## Controller", "", "State transitions (t from the first frame [s]): "
             + (", ".join(f"{t['state']} @ {t['t_s']:.3f}" for t in controller["transitions"]) or "none recorded")]
    extra = {k: v for k, v in controller.items() if k != "transitions"}
    if extra:
        lines += ["", "| item | value |", "|---|---|"] + [f"| {k} | {_fmt(v)} |" for k, v in extra.items()]
    return "\n".join(lines)


def _config_section(report: RunReport) -> str:
    lines = ["## Run configuration", ""]
    if not report.run_config:
        return "\n".join(lines + ["Not in the file."])
    lines += ["| item | value |", "|---|---|"]
    lines += [f"| {key} | `{json.dumps(value)}` |" for key, value in report.run_config.items()]
    return "\n".join(lines)


def _fmt(value: Any) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(f"{k} {_fmt(v)}" for k, v in value.items()) or "none"
    return str(value)


def _ms(value: float | None) -> str:
    return "n/a" if value is None else f"{value * 1e3:.3f}"
