"""The fixed-vs-float accuracy report as JSON, Markdown and PNG figures (from ``hil.studies.accuracy``).

``report_json`` is the machine-readable summary (``flexlink accuracy --json``); ``write_report``
writes ``accuracy.json``, ``accuracy.md`` and ``figures/accuracy_*.png`` into a directory.
NaN (a sweep point that could not run) is written as ``null``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from firmware_model.tables import TableError  # noqa: E402
from hil.core.metrics import RunMetrics  # noqa: E402
from hil.core.plots import plot_runs  # noqa: E402
from hil.studies.accuracy import GOAL_RMS_TIP_DIFF_REL, AccuracyReport, TwinCheck, goal_shortfalls
from hil.studies.accuracy_compare import OPEN_LOOP_TOLERANCE_LSB, ErrorStats, OpenLoopComparison
from hil.studies.accuracy_sweep import MASTER_GUARD_BITS, SWEEP_FIELDS, SweepPoint

FIGURES = ("closed_loop", "difference", "open_loop", "sweep")
"""Figure names: ``figures/accuracy_<name>.png``."""

METRIC_ROWS = (
    ("converged", "converged"),
    ("rise_time_s", "rise time [s]"),
    ("overshoot_pct", "overshoot [%]"),
    ("undershoot_pct", "undershoot [%]"),
    ("settling_time_s", "settling time [s]"),
    ("steady_state_error_rad", "steady-state error [rad]"),
    ("rms_error_rad", "RMS tracking error [rad]"),
    ("peak_torque_nm", "peak torque [N·m]"),
)


def number(value: float) -> float | None:
    """``value`` as a JSON number (``None`` for NaN / inf)."""
    return float(value) if math.isfinite(value) else None


def _stats(prefix: str, stats: ErrorStats, unit: str) -> dict[str, float | None]:
    return {f"{prefix}_max_{unit}": number(stats.max), f"{prefix}_rms_{unit}": number(stats.rms)}


def _table(prefix: str, error: TableError) -> dict[str, float | int]:
    return {f"{prefix}_max_error_lsb": error.max_lsb, f"{prefix}_rms_error_lsb": error.rms_lsb,
            f"{prefix}_max_vs_rounded_lsb": error.max_vs_rounded_lsb, f"{prefix}_inputs": error.inputs}


def _open_loop(prefix: str, comparison: OpenLoopComparison) -> dict[str, float | int | None]:
    return {
        f"{prefix}_torque_max_error_lsb": number(comparison.torque_lsb.max),
        f"{prefix}_torque_rms_error_lsb": number(comparison.torque_lsb.rms),
        f"{prefix}_torque_max_error_nm": number(comparison.torque_nm.max),
        f"{prefix}_torque_rms_error_nm": number(comparison.torque_nm.rms),
        f"{prefix}_weight_max_diff": comparison.weight_diff_max,
        f"{prefix}_steps": int(comparison.torque_diff_lsb.size),
    }


def _sweep_point(point: SweepPoint) -> dict[str, Any]:
    return {"field": point.field, "bits": point.bits, "rms_tip_diff_rel": number(point.tip_rel.rms),
            "max_tip_diff_rel": number(point.tip_rel.max),
            "open_loop_torque_max_error_lsb": number(point.torque_lsb.max),
            "open_loop_torque_rms_error_lsb": number(point.torque_lsb.rms), "converged": point.converged,
            "saturations": point.saturations, "error": point.error}


def _check(check: TwinCheck) -> dict[str, Any]:
    return {"name": check.name, "length_m": check.length_m, "rms_tip_diff_rel": number(check.tip_rel.rms),
            "max_tip_diff_rel": number(check.tip_rel.max), "sensitivity_rms_tip_diff_rel": number(check.sensitivity_rel.rms),
            "float_converged": check.float_converged, "fixed_converged": check.fixed_converged, "goal_met": check.goal_met,
            "goal_shortfalls": list(check.shortfalls)}


def shortfalls(report: AccuracyReport) -> tuple[str, ...]:
    """Why the main configuration misses the goal (``goal_shortfalls``); empty when it meets it."""
    c = report.closed_loop
    return goal_shortfalls(c.tip_rel.rms, c.float_run.metrics, c.fixed_run.metrics)


def goal_met(report: AccuracyReport) -> bool:
    """The main configuration meets the goal: RMS tip difference <= 1 % and float and fixed both converged."""
    return not shortfalls(report)


def report_json(report: AccuracyReport) -> dict[str, Any]:
    """The JSON object of ``flexlink accuracy`` (flat headline numbers, the sweep and checks as lists)."""
    p, c = report.primitives, report.closed_loop
    fixed_counters, float_counters = c.fixed_run.counters, c.float_run.counters
    return (
        _table("tanh", p.tanh) | _table("sin", p.sin) | _table("cos", p.cos)
        | _open_loop("open_loop", report.open_loop_frozen) | _open_loop("open_loop_learning", report.open_loop_learning)
        | _stats("closed_loop_tip_diff", c.tip_rad, "rad")
        | {
            "closed_loop_max_tip_diff_rel": number(c.tip_rel.max),
            "closed_loop_rms_tip_diff_rel": number(c.tip_rel.rms),
            "closed_loop_sensitivity_rms_tip_diff_rel": number(c.sensitivity_rel.rms),
            "closed_loop_weight_diff_norm_max": float(np.max(c.weight_diff_norm)),
            "closed_loop_weight_diff_norm_final": float(c.weight_diff_norm[-1]),
            "step_amplitude_rad": c.step_amplitude_rad,
            "float_converged": c.float_run.metrics.converged,
            "fixed_converged": c.fixed_run.metrics.converged,
            "float_saturations": float_counters["saturations"],
            "fixed_saturations": fixed_counters["saturations"],
            "float_torque_clamps": float_counters["torque_clamps"],
            "fixed_torque_clamps": fixed_counters["torque_clamps"],
            "float_metrics": _metrics_json(c.float_run.metrics),
            "fixed_metrics": _metrics_json(c.fixed_run.metrics),
            "goal_rms_tip_diff_rel": GOAL_RMS_TIP_DIFF_REL,
            "goal_met": goal_met(report),
            "goal_shortfalls": list(shortfalls(report)),
            "sweep_duration_s": report.sweep_duration_s,
            "float_converged_sweep": report.float_converged_sweep,
            "sweep_sensitivity_rms_tip_diff_rel": number(report.sensitivity_sweep_rel.rms),
            "sweep": [_sweep_point(point) for point in report.sweep],
            "smallest_converging_bits": {f: report.smallest_converging_bits(f) for f in _swept_fields(report)},
            "smallest_bits_within_goal": {f: report.smallest_bits_within_goal(f) for f in _swept_fields(report)},
            "smallest_bits_open_loop_tolerance": {f: report.smallest_bits_open_loop(f) for f in _swept_fields(report)},
            "checks": [_check(check) for check in report.checks],
            "formats": dataclasses.asdict(report.formats),
            "settings": report.settings.as_dict(),
        }
    )


def _metrics_json(metrics: RunMetrics) -> dict[str, Any]:
    data = metrics.as_dict()
    return {key: data[key] for key, _ in METRIC_ROWS}


def _swept_fields(report: AccuracyReport) -> list[str]:
    return [f for f in SWEEP_FIELDS if any(p.field == f for p in report.sweep)]


# -- figures --------------------------------------------------------------------------------
def figure_path(out: Path, name: str) -> Path:
    """``out/figures/accuracy_<name>.png``."""
    return out / "figures" / f"accuracy_{name}.png"


def write_figures(report: AccuracyReport, out: Path) -> list[Path]:
    """The four PNGs of the report into ``out/figures``."""
    (out / "figures").mkdir(parents=True, exist_ok=True)
    c = report.closed_loop
    length = report.settings.plant.beam.length_m
    paths = [plot_runs({"float": c.float_run.trajectory, "fixed": c.fixed_run.trajectory},
                       figure_path(out, "closed_loop"), f"float vs fixed ANN, L = {length:g} m")]
    for name, draw in (("difference", _difference), ("open_loop", _open_loop_figure), ("sweep", _sweep_figure)):
        fig = draw(report)
        fig.tight_layout()
        fig.savefig(figure_path(out, name), dpi=120)
        plt.close(fig)
        paths.append(figure_path(out, name))
    return paths


def _difference(report: AccuracyReport) -> plt.Figure:
    c = report.closed_loop
    t = c.float_run.trajectory.array("time_s")
    fig, (tip, weights) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    tip.plot(t, 100.0 * c.tip_diff_rad / c.step_amplitude_rad, lw=0.8)
    tip.axhline(100 * GOAL_RMS_TIP_DIFF_REL, color="k", ls=":", lw=0.8, label="±1 % of the step")
    tip.axhline(-100 * GOAL_RMS_TIP_DIFF_REL, color="k", ls=":", lw=0.8)
    tip.set_ylabel("tip fixed − float [% of step]")
    tip.set_title("closed loop: fixed minus float")
    tip.legend(loc="best", fontsize="small")
    weights.semilogy(t, np.maximum(c.weight_diff_norm, 1e-16), lw=0.8)
    weights.set_ylabel("‖W_fixed − W_float‖")
    weights.set_xlabel("time [s]")
    for axes in (tip, weights):
        axes.grid(True, alpha=0.3)
    return fig


def _open_loop_figure(report: AccuracyReport) -> plt.Figure:
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.5), sharey=True)
    for ax, comparison in zip(axes, (report.open_loop_frozen, report.open_loop_learning)):
        diff = comparison.torque_diff_lsb
        edges = np.arange(diff.min() - 0.5, diff.max() + 1.5)
        ax.hist(diff, bins=edges, rwidth=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("torque fixed − float [LSB Q15]")
        ax.set_title(f"open loop, learning {'on' if comparison.learning else 'frozen'}")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("steps")
    return fig


def _sweep_figure(report: AccuracyReport) -> plt.Figure:
    fig, (tip, torque) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for index, name in enumerate(_swept_fields(report)):
        points = [p for p in report.sweep if p.field == name and p.error is None]
        bits = [p.bits for p in points]
        tip.semilogy(bits, [100.0 * max(p.tip_rel.rms, 1e-9) for p in points], marker="o", color=f"C{index}", label=name)
        failed = [(p.bits, 100.0 * max(p.tip_rel.rms, 1e-9)) for p in points if not p.converged]
        if failed:
            tip.scatter(*zip(*failed), marker="x", s=80, color=f"C{index}", zorder=3)
        torque.semilogy(bits, [max(p.torque_lsb.rms, 1e-3) for p in points], marker="o", color=f"C{index}", label=name)
    tip.axhline(100 * GOAL_RMS_TIP_DIFF_REL, color="k", ls=":", lw=0.8, label="goal 1 %")
    tip.axhline(100 * report.sensitivity_sweep_rel.rms, color="0.5", ls="--", lw=0.8, label="float kicked by 1 LSB")
    tip.set_ylabel("closed loop: RMS tip diff [% of step]")
    tip.set_title(f"word-length sweep ({report.sweep_duration_s:g} s runs; × = fixed run not converged)")
    torque.set_ylabel("open loop: RMS torque diff [LSB]")
    torque.set_xlabel("fractional bits")
    for axes in (tip, torque):
        axes.legend(loc="best", fontsize="small")
        axes.grid(True, which="both", alpha=0.3)
    return fig


# -- markdown -------------------------------------------------------------------------------
def _yes(flag: bool | None) -> str:
    """yes / no; None (a verdict on a run too short for 3 steps): "too short"."""
    return "too short" if flag is None else "yes" if flag else "no"


def _pct(value: float) -> str:
    return "—" if not math.isfinite(value) else f"{100 * value:.3g} %"


def _cell(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return _yes(value)
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def markdown(report: AccuracyReport, command: str) -> str:
    """The Markdown report; ``command`` is the command line that produced it."""
    return "\n".join((
        "# Fixed point vs float: accuracy report",
        "",
        f"Generated by `{command}`.",
        "",
        _summary_section(report),
        _primitives_section(report),
        _open_loop_section(report),
        _closed_loop_section(report),
        _sweep_section(report),
        _checks_section(report),
    ))


def _summary_section(report: AccuracyReport) -> str:
    c = report.closed_loop
    s = report.settings
    cfg = report.settings.controller_settings
    verdict = "**met**" if goal_met(report) else f"**not met** ({'; '.join(shortfalls(report))})"
    lines = [
        "## Summary",
        "",
        f"Plant: L = {s.plant.beam.length_m:g} m, ζ = {s.plant.beam.modal_damping:g}, "
        f"b = {s.plant.beam.hub_friction_nms:g} N·m·s, {s.plant.fidelity} model, {s.plant.integrator}, "
        f"torque limit {s.plant.torque_limit_nm:g} N·m. Reference `{s.reference}`, {s.duration_s:g} s of online learning. "
        f"Controller settings: {', '.join(f'{k} = {v}' for k, v in cfg.items()) or 'defaults'}.",
        "",
        f"- Goal (RMS closed-loop tip difference ≤ {_pct(GOAL_RMS_TIP_DIFF_REL)} of the step, float and fixed "
        f"both converge): {verdict} — RMS {_pct(c.tip_rel.rms)}, max {_pct(c.tip_rel.max)}; "
        f"float converged {_yes(c.float_run.metrics.converged)}, fixed converged {_yes(c.fixed_run.metrics.converged)}.",
        f"- Sensitivity of the loop itself: float against the same float loop whose first torque command "
        f"is one LSB off gives RMS {_pct(c.sensitivity_rel.rms)}. When this is as large as the fixed-vs-float "
        "figure, the difference is the loop amplifying any perturbation (chaotic learning transients), "
        "not fixed-point error.",
        f"- Per step (open loop, identical inputs): torque within {_cell(report.open_loop_frozen.torque_lsb.max)} LSB "
        f"frozen and {_cell(report.open_loop_learning.torque_lsb.max)} LSB learning.",
        "",
    ]
    return "\n".join(lines)


def _primitives_section(report: AccuracyReport) -> str:
    p = report.primitives
    rows = [f"| {name} | {e.inputs} | {e.max_lsb:.3f} | {e.rms_lsb:.3f} | {e.max_vs_rounded_lsb} |"
            for name, e in (("tanh", p.tanh), ("sin", p.sin), ("cos", p.cos))]
    return "\n".join([
        "## 1. Primitive tables",
        "",
        "Every input of the table's range: tanh over all Q.P pre-activations in [−8, 8], sin and cos over "
        "every encoder count of one revolution. Error in LSB of Q15 against the real value; the last column "
        "against the best rounded Q15 value.",
        "",
        "| table | inputs | max [LSB] | RMS [LSB] | max vs rounded [LSB] |",
        "|---|---|---|---|---|",
        *rows,
        "",
    ])


def _open_loop_section(report: AccuracyReport) -> str:
    rows = []
    for comparison in (report.open_loop_frozen, report.open_loop_learning):
        rows.append(
            f"| {'on' if comparison.learning else 'frozen'} | {comparison.torque_diff_lsb.size} "
            f"| {comparison.torque_lsb.max:.0f} | {comparison.torque_lsb.rms:.3f} "
            f"| {comparison.torque_nm.max:.3g} | {comparison.torque_nm.rms:.3g} | {comparison.weight_diff_max:.3g} |")
    return "\n".join([
        "## 2. Open loop, per step",
        "",
        "The measurements of the float closed-loop run, replayed into fresh float and fixed controllers "
        "from the same initial weights. Torque difference fixed − float of the Q15 command "
        "(1 LSB = torque limit / 32768).",
        "",
        "| learning | steps | max [LSB] | RMS [LSB] | max [N·m] | RMS [N·m] | max weight diff at end |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        "![open-loop torque difference](figures/accuracy_open_loop.png)",
        "",
    ])


def _closed_loop_section(report: AccuracyReport) -> str:
    c = report.closed_loop
    f_m, x_m = _metrics_json(c.float_run.metrics), _metrics_json(c.fixed_run.metrics)
    metric_rows = [f"| {label} | {_cell(f_m[key])} | {_cell(x_m[key])} |" for key, label in METRIC_ROWS]
    counters = [f"| {label} | {c.float_run.counters[key]} | {c.fixed_run.counters[key]} |"
                for key, label in (("saturations", "saturations (input clips, signal stores)"),
                                   ("torque_clamps", "torque clamps"))]
    return "\n".join([
        "## 3. Closed loop",
        "",
        "Float and fixed each in their own loop on the same plant and reference, from the same initial weights.",
        "",
        f"- tip difference fixed − float: max {c.tip_rad.max:.3g} rad ({_pct(c.tip_rel.max)} of the "
        f"{c.step_amplitude_rad:g} rad step), RMS {c.tip_rad.rms:.3g} rad ({_pct(c.tip_rel.rms)})",
        f"- float vs float with its first torque command one LSB off: "
        f"max {_pct(c.sensitivity_rel.max)}, RMS {_pct(c.sensitivity_rel.rms)}",
        f"- weight divergence ‖W_fixed − W_float‖: max {np.max(c.weight_diff_norm):.3g}, "
        f"at the end {c.weight_diff_norm[-1]:.3g} (fixed: its master weights)",
        "",
        "| metric (last step) | float | fixed |",
        "|---|---|---|",
        *metric_rows,
        *counters,
        "",
        "![closed loop, float vs fixed](figures/accuracy_closed_loop.png)",
        "",
        "![closed-loop differences](figures/accuracy_difference.png)",
        "",
    ])


def _sweep_section(report: AccuracyReport) -> str:
    fields = _swept_fields(report)
    if not fields:
        return ""
    rows = [f"| {p.field} | {p.bits} | {_cell(p.torque_lsb.max)} | {p.torque_lsb.rms:.3g} | {_pct(p.tip_rel.rms)} "
            f"| {_pct(p.tip_rel.max)} | {_yes(p.converged)} | {p.saturations} | {p.error or ''} |" for p in report.sweep]
    smallest = [f"- `{f}`: open-loop torque within {OPEN_LOOP_TOLERANCE_LSB} LSB from "
                f"{_cell(report.smallest_bits_open_loop(f))} bits on; closed loop converges from "
                f"{_cell(report.smallest_converging_bits(f))} bits on and meets the 1 % goal from "
                f"{_cell(report.smallest_bits_within_goal(f))} bits on" for f in fields]
    return "\n".join([
        "## 4. Word-length sweep",
        "",
        f"Each point: the fixed controller with one format changed, in its own closed loop for "
        f"{report.sweep_duration_s:g} s (shorter than the main run to keep the sweep bounded), against the first "
        f"{report.sweep_duration_s:g} s of the float run (float converged over that span: "
        f"{_yes(report.float_converged_sweep)}). `weight_frac_bits` W moves the master with it "
        f"(M = W + {MASTER_GUARD_BITS}); `signal_frac_bits` is the format of the physical signals and learning deltas. "
        "Activations stay Q15 (the firmware's torque command and tables). Open loop: the float run's "
        "measurements replayed into the fixed controller of each format, learning on — the arithmetic alone. "
        "Closed loop: the behaviour, which also carries the loop's own sensitivity: the float loop kicked by "
        f"one LSB once differs from itself by RMS {_pct(report.sensitivity_sweep_rel.rms)} over the same span, "
        "so closed-loop points below that line are noise, not resolution.",
        "",
        "| field | bits | open-loop torque max [LSB] | RMS [LSB] | closed-loop RMS tip diff | max tip diff "
        "| fixed converged | saturations | error |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        *smallest,
        "",
        "![word-length sweep](figures/accuracy_sweep.png)",
        "",
    ])


def _checks_section(report: AccuracyReport) -> str:
    if not report.checks:
        return ""
    rows = [f"| {c.name} | {c.length_m:g} | {_pct(c.tip_rel.rms)} | {_pct(c.tip_rel.max)} | {_pct(c.sensitivity_rel.rms)} "
            f"| {_yes(c.float_converged)} | {_yes(c.fixed_converged)} | **{_yes(c.goal_met)}** |" for c in report.checks]
    return "\n".join([
        "## 5. The goal on the paper's cases",
        "",
        "Each case of `flexlink paper` (its own plant, gains, learning rate and duration), float and fixed in "
        "their own loops; \"sensitivity\" is the one-LSB-kicked float against float as in section 3.",
        "",
        "| case | L [m] | RMS tip diff | max tip diff | sensitivity RMS | float converged | fixed converged | goal met |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
    ])


def write_report(report: AccuracyReport, out: Path, command: str) -> list[Path]:
    """``accuracy.json``, ``accuracy.md`` and the figures into ``out`` (created); returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out / "accuracy.json", out / "accuracy.md"
    json_path.write_text(json.dumps(report_json(report), indent=2) + "\n")
    figures = write_figures(report, out)
    md_path.write_text(markdown(report, command))
    return [json_path, md_path, *figures]
