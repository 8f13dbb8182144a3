"""Fixed-point vs float accuracy of the ANN tip controller: the numbers behind ``flexlink accuracy``.

Four comparisons, each between ``FixedController`` and its float64 twin ``FloatController``
(building blocks in ``hil.studies.accuracy_compare``):

1. Primitives: the tanh and sine/cosine tables against float math over their whole input range.
2. Open loop: both controllers fed the same recorded measurement sequence from the same weights.
3. Closed loop: each controller in its own loop on the same plant and reference.
4. Word-length sweep (``hil.studies.accuracy_sweep``).

The float run is deterministic, so a shorter run is exactly the start of a longer one: the sweep
compares against the first samples of the float run of part 3.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

from firmware_model.config import FixedFormats
from hil.core.metrics import RunMetrics, verdict_reason
from hil.core.reference import parse_reference
from hil.core.settings import SimSettings, prepare, verdict_basis
from hil.studies.accuracy_compare import (
    OPEN_LOOP_TOLERANCE_LSB,
    ClosedLoopComparison,
    ErrorStats,
    OpenLoopComparison,
    PrimitiveAccuracy,
    Progress,
    closed_loop_comparison,
    open_loop_comparison,
    primitive_accuracy,
    recorded_measurements,
    run_loop,
    sensitivity_run,
    tip_rel,
    trajectory_metrics,
)
from hil.studies.accuracy_sweep import SWEEP_FIELDS, SweepPoint, smallest_bits, sweep_point, sweep_reference

GOAL_RMS_TIP_DIFF_REL = 0.01
"""Goal for the default formats: closed-loop RMS tip difference <= 1 % of the step amplitude."""


def goal_shortfalls(tip_rms_rel: float, float_metrics: RunMetrics, fixed_metrics: RunMetrics) -> tuple[str, ...]:
    """Why fixed vs float misses the goal; empty when it is met.

    The goal: RMS tip difference (``tip_rms_rel``, a fraction of the step) at most
    ``GOAL_RMS_TIP_DIFF_REL``, and both loops converged by the verdict (``hil.core.metrics``). Two
    loops that do not converge can agree closely (the same limit cycle): that is no goal met.
    """
    found = [] if tip_rms_rel <= GOAL_RMS_TIP_DIFF_REL else [
        f"RMS tip difference {100 * tip_rms_rel:.3g} % > {100 * GOAL_RMS_TIP_DIFF_REL:g} % of the step"]
    for name, metrics in (("float", float_metrics), ("fixed", fixed_metrics)):
        if metrics.converged is not True:
            found.append(f"{name} {metrics.verdict} ({verdict_reason(metrics)})")
    return tuple(found)


@dataclass(frozen=True)
class TwinCheck:
    """Float and fixed closed loops of one configuration, scored against the goal.

    name: the configuration (a paper case). tip_rel: fixed vs float tip difference / step.
    sensitivity_rel: kicked float vs float (``sensitivity_run``), same scale. shortfalls: why the
    goal is not met (``goal_shortfalls``; empty when it is).
    """

    name: str
    length_m: float
    tip_rel: ErrorStats
    sensitivity_rel: ErrorStats
    float_converged: bool | None
    fixed_converged: bool | None
    shortfalls: tuple[str, ...]

    @property
    def goal_met(self) -> bool:
        """RMS tip difference within the goal, and both loops converged."""
        return not self.shortfalls


def twin_check(name: str, settings: SimSettings) -> TwinCheck:
    """Run ``settings`` in float, in fixed point and as the kicked float; compare the tips."""
    float_run, fixed_run = (run_loop(dataclasses.replace(settings, controller=kind)) for kind in ("float", "fixed"))
    step = parse_reference(settings.reference).step_amplitude_rad
    sensitivity = sensitivity_run(settings)
    tip = tip_rel(fixed_run, float_run, step)
    return TwinCheck(name, settings.plant.beam.length_m, tip, tip_rel(sensitivity, float_run, step),
                     float_run.metrics.converged, fixed_run.metrics.converged,
                     goal_shortfalls(tip.rms, float_run.metrics, fixed_run.metrics))


# -- the whole report -----------------------------------------------------------------------
@dataclass(frozen=True)
class AccuracyReport:
    """Everything ``flexlink accuracy`` reports (see the module docstring for the four parts).

    formats: the fixed-point formats of the main runs.
    sweep_duration_s: length of each sweep run (the float reference is cut to it);
    float_converged_sweep: the float loop's verdict over that shorter duration;
    sensitivity_sweep_rel: the one-LSB-kicked float against float over it (the sweep's noise floor).
    """

    settings: SimSettings
    formats: FixedFormats
    primitives: PrimitiveAccuracy
    open_loop_frozen: OpenLoopComparison
    open_loop_learning: OpenLoopComparison
    closed_loop: ClosedLoopComparison
    sweep_duration_s: float
    float_converged_sweep: bool | None
    sensitivity_sweep_rel: ErrorStats
    sweep: tuple[SweepPoint, ...]
    checks: tuple[TwinCheck, ...]

    def smallest_converging_bits(self, name: str) -> int | None:
        """Smallest fractional bits of ``name`` from which every swept fixed run converges."""
        return smallest_bits([p for p in self.sweep if p.field == name], lambda p: p.converged)

    def smallest_bits_open_loop(self, name: str) -> int | None:
        """Smallest fractional bits of ``name`` from which every open-loop replay is within ``OPEN_LOOP_TOLERANCE_LSB``."""
        return smallest_bits([p for p in self.sweep if p.field == name],
                             lambda p: p.error is None and p.torque_lsb.max <= OPEN_LOOP_TOLERANCE_LSB)

    def smallest_bits_within_goal(self, name: str) -> int | None:
        """Smallest fractional bits of ``name`` from which every swept run meets the 1 % RMS goal."""
        return smallest_bits([p for p in self.sweep if p.field == name],
                             lambda p: p.error is None and p.tip_rel.rms <= GOAL_RMS_TIP_DIFF_REL)


def check_sweep_duration(settings: SimSettings, sweep_duration_s: float) -> None:
    """``ValueError`` unless two periods <= ``sweep_duration_s`` [s] <= ``settings.duration_s``."""
    if not 2 * settings.plant.period_s <= sweep_duration_s <= settings.duration_s:
        raise ValueError(f"sweep_duration_s = {sweep_duration_s!r} is out of range; allowed "
                         f"{2 * settings.plant.period_s:g} <= sweep_duration_s <= duration_s = {settings.duration_s:g}")


def accuracy_report(
    settings: SimSettings,
    sweep_bits: Sequence[int],
    sweep_duration_s: float,
    sweep_fields: Sequence[str] = SWEEP_FIELDS,
    checks: Sequence[tuple[str, SimSettings]] = (),
    progress: Progress | None = None,
) -> AccuracyReport:
    """Run the four comparisons for ``settings`` (its ``controller`` is ignored: both twins run).

    sweep_bits: fractional bits to try per field of ``sweep_fields`` (empty: no sweep).
    sweep_duration_s: length of each sweep run, at most ``settings.duration_s``.
    checks: further (name, settings) configurations to compare in closed loop (``TwinCheck``).
    """
    check_sweep_duration(settings, sweep_duration_s)
    say = progress or (lambda message: None)
    parts = prepare(settings)
    step = parts.reference.step_amplitude_rad
    say("primitive tables")
    primitives = primitive_accuracy(parts.config.formats.preact_frac_bits, parts.config.encoder_counts_per_rev)
    say("closed loop, float")
    float_run = run_loop(dataclasses.replace(settings, controller="float"), record_weights=True)
    say("closed loop, fixed")
    fixed_run = run_loop(dataclasses.replace(settings, controller="fixed"), record_weights=True)
    say("closed loop, float with a one-LSB kick")
    sensitivity = sensitivity_run(settings)
    say("open loop replay")
    measurements = recorded_measurements(float_run.trajectory, parts.config.encoder_counts_per_rev)
    frozen, learning = (open_loop_comparison(parts.config, float_run.initial_weights, measurements, on) for on in (False, True))
    periods = round(sweep_duration_s / settings.plant.period_s)
    sweep_settings = dataclasses.replace(settings, duration_s=sweep_duration_s)
    reference = sweep_reference(float_run, periods, step)
    points = []
    for name in sweep_fields:
        for bits in sweep_bits:
            say(f"sweep {name} = {bits}")
            points.append(sweep_point(sweep_settings, name, bits, reference))
    done_checks = []
    for name, check_settings in checks:
        say(f"closed loops of {name}")
        done_checks.append(twin_check(name, check_settings))
    return AccuracyReport(
        settings=settings,
        formats=parts.config.formats,
        primitives=primitives,
        open_loop_frozen=frozen,
        open_loop_learning=learning,
        closed_loop=closed_loop_comparison(float_run, fixed_run, sensitivity, step),
        sweep_duration_s=sweep_duration_s,
        float_converged_sweep=trajectory_metrics(float_run.trajectory, verdict_basis(parts.plant), periods).converged,
        sensitivity_sweep_rel=ErrorStats.of(
            (sensitivity.trajectory.array("tip_rad") - float_run.trajectory.array("tip_rad"))[:periods] / step),
        sweep=tuple(points),
        checks=tuple(done_checks),
    )
