"""Fixed-point vs float accuracy of the ANN tip controller: the numbers behind ``flexlink accuracy``.

Four comparisons, each between ``FixedController`` and its float64 twin ``FloatController``:

1. Primitives: the tanh and sine/cosine tables against float math over their whole input range
   (``firmware_model.tables.tanh_error_lsb`` / ``trig_error_lsb``), in LSB of Q15.
2. Open loop: both controllers fed the same recorded measurement sequence (from the float
   closed-loop run) from the same initial weights; per-step torque-command difference in LSB of
   the Q15 command (``torque_limit_nm / 32768``) and in N*m, learning frozen and learning on.
3. Closed loop: each controller in its own loop on the same plant and reference; tip-angle
   difference (also relative to the reference's step amplitude), both runs' metrics, the
   divergence of the weights over time, saturation and clamp counts.
4. Word-length sweep: a ``FixedFormats`` field swept over a range of fractional bits, each
   point a fixed-point closed-loop run scored against the float run over the same (possibly
   shorter) duration.

The float run is deterministic, so a shorter run is exactly the start of a longer one: the sweep
compares against the first samples of the float run of part 3.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_model.config import ControllerConfig, FixedFormats
from firmware_model.fixed import INT16_MAX
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import Command, Controller, ControllerState, Measurement
from firmware_model.tables import TableError, TanhTable, TrigTable, tanh_error_lsb, trig_error_lsb
from firmware_model.weights import Weights
from hil.core.metrics import RunMetrics, VerdictBasis, run_metrics
from hil.core.reference import parse_reference
from hil.core.settings import SimSettings, prepare, verdict_basis
from hil.core.trajectory import Q15_ONE, Trajectory, setpoint_counts
from hil.studies.closed_loop import ClosedLoop

GOAL_RMS_TIP_DIFF_REL = 0.01
"""Goal for the default formats: closed-loop RMS tip difference <= 1 % of the step amplitude."""

OPEN_LOOP_TOLERANCE_LSB = 4
"""Open-loop torque tolerance with learning on (``docs/fixed-point.md``: <= 3 LSB measured, tests allow 4)."""

SWEEP_FIELDS = ("weight_frac_bits", "signal_frac_bits")
"""``FixedFormats`` fields the sweep can vary (activations are fixed at Q15 by the firmware)."""

MASTER_GUARD_BITS = 16
"""Sweeping the weights keeps the master this many bits finer than the forward weights (the default 40 - 24)."""

Progress = Callable[[str], None]


@dataclass(frozen=True)
class ErrorStats:
    """Maximum |difference| and RMS difference of a series (its unit is the caller's)."""

    max: float
    rms: float

    @classmethod
    def of(cls, difference: np.ndarray) -> ErrorStats:
        """Statistics of ``difference`` (NaN when it is empty or not finite)."""
        d = np.asarray(difference, dtype=float)
        if d.size == 0 or not np.all(np.isfinite(d)):
            return cls(math.nan, math.nan)
        return cls(float(np.max(np.abs(d))), float(np.sqrt(np.mean(d * d))))


# -- 1. primitives --------------------------------------------------------------------------
@dataclass(frozen=True)
class PrimitiveAccuracy:
    """Table errors in LSB of Q15 (``TableError``: max, RMS, vs best rounded, inputs measured)."""

    tanh: TableError
    sin: TableError
    cos: TableError


def primitive_accuracy(preact_frac_bits: int, counts_per_rev: int) -> PrimitiveAccuracy:
    """tanh over every Q.P input in [-8, 8], sin and cos over every encoder count (about 1 s)."""
    sin, cos = trig_error_lsb(TrigTable(counts_per_rev))
    return PrimitiveAccuracy(tanh_error_lsb(TanhTable(preact_frac_bits)), sin, cos)


# -- 2. open loop ---------------------------------------------------------------------------
def recorded_measurements(trajectory: Trajectory, counts_per_rev: int) -> list[Measurement]:
    """The ``Measurement`` of every period of ``trajectory`` in which all sensors delivered.

    Rebuilt with the closed loop's own ``setpoint_counts``, so they equal what its controller saw.
    """
    return [
        Measurement(encoder, tuple(strain), setpoint_counts(reference, counts_per_rev), setpoint_counts(tip, counts_per_rev))
        for encoder, strain, reference, tip in zip(
            trajectory.encoder_counts, trajectory.strain_adc, trajectory.reference_rad, trajectory.tip_rad)
        if encoder is not None and None not in strain
    ]


def replay_torques_q15(controller: Controller, measurements: Sequence[Measurement]) -> np.ndarray:
    """Enable ``controller`` and step it through ``measurements``; the Q15 torque commands."""
    controller.enable()
    return np.array([controller.step(m).torque_q15 for m in measurements], dtype=np.int64)


@dataclass(frozen=True)
class OpenLoopComparison:
    """Fixed minus float torque command on identical inputs and initial weights.

    learning: whether both learned. torque_diff_lsb: per step, LSB of the Q15 command.
    torque_lsb / torque_nm: its statistics in LSB and in N*m. weight_diff_max: largest
    |fixed - float| weight at the end (0-ish when frozen: the quantisation of the start).
    """

    learning: bool
    torque_diff_lsb: np.ndarray
    torque_lsb: ErrorStats
    torque_nm: ErrorStats
    weight_diff_max: float


def open_loop_comparison(
    config: ControllerConfig, weights: Weights, measurements: Sequence[Measurement], learning: bool
) -> OpenLoopComparison:
    """Replay ``measurements`` into fresh float and fixed controllers of ``config``, learning on or off."""
    config = dataclasses.replace(config, learning_enabled=learning)
    float_c, fixed_c = FloatController(config, weights.copy()), FixedController(config, weights.copy())
    diff = replay_torques_q15(fixed_c, measurements) - replay_torques_q15(float_c, measurements)
    lsb_nm = config.torque_limit_nm / Q15_ONE
    return OpenLoopComparison(
        learning=learning,
        torque_diff_lsb=diff,
        torque_lsb=ErrorStats.of(diff),
        torque_nm=ErrorStats.of(diff * lsb_nm),
        weight_diff_max=float(np.max(np.abs(weight_vector(fixed_c.weights) - weight_vector(float_c.weights)))),
    )


# -- 3. closed loop -------------------------------------------------------------------------
def weight_vector(weights: Weights) -> np.ndarray:
    """All weights (hidden row-major, then output) as one vector."""
    return np.concatenate((weights.hidden.ravel(), weights.output))


@dataclass
class LoopRun:
    """One closed-loop run: trajectory, metrics, final counters and (optionally) the weights per period.

    weights: (periods, n) weight vectors after each period (fixed: its master weights), or an
    empty array when not recorded. initial_weights: the weights the run started from.
    """

    settings: SimSettings
    trajectory: Trajectory
    metrics: RunMetrics
    counters: dict[str, int]
    initial_weights: Weights
    weights: np.ndarray


def run_loop(settings: SimSettings, record_weights: bool = False, kick: bool = False) -> LoopRun:
    """Run ``settings`` in the in-process closed loop (telemetry off; weights per period if asked).

    kick: move the first torque command by one LSB (``FirstCommandKick``).
    """
    parts = prepare(settings)
    controller = parts.controller
    initial = controller.weights.copy()
    driver = FirstCommandKick(controller) if kick else controller
    loop = ClosedLoop(parts.plant, driver, parts.reference, record_telemetry=False)
    history: list[np.ndarray] = []

    def record(k: int, total: int) -> None:
        history.append(weight_vector(controller.weights))

    trajectory = loop.run(settings.duration_s, record if record_weights else None)
    return LoopRun(settings, trajectory, trajectory_metrics(trajectory, verdict_basis(parts.plant)),
                   controller.safety.counters(), initial,
                   np.array(history))


def trajectory_metrics(trajectory: Trajectory, basis: VerdictBasis, periods: int | None = None) -> RunMetrics:
    """``run_metrics`` of the first ``periods`` rows of ``trajectory`` (all when ``None``)."""
    cut = slice(0, periods)
    return run_metrics(*(trajectory.array(name)[cut] for name in ("time_s", "tip_rad", "reference_rad", "applied_torque_nm")),
                       basis)


@dataclass(frozen=True)
class ClosedLoopComparison:
    """Float and fixed each in their own loop (same plant, reference, initial weights).

    tip_diff_rad: fixed minus float tip angle per period; tip_rad its statistics [rad],
    tip_rel the same divided by the step amplitude. weight_diff_norm: Euclidean norm of the
    fixed-minus-float weight vector after each period. sensitivity_rel: ``sensitivity_run``
    minus float, relative to the step (the loop's own amplification of a one-LSB kick).
    """

    float_run: LoopRun
    fixed_run: LoopRun
    step_amplitude_rad: float
    tip_diff_rad: np.ndarray
    tip_rad: ErrorStats
    tip_rel: ErrorStats
    weight_diff_norm: np.ndarray
    sensitivity_rel: ErrorStats


def closed_loop_comparison(
    float_run: LoopRun, fixed_run: LoopRun, sensitivity: LoopRun, step_amplitude_rad: float
) -> ClosedLoopComparison:
    """Compare runs of equal length (float and fixed with weights recorded; ``sensitivity_run``)."""
    diff = fixed_run.trajectory.array("tip_rad") - float_run.trajectory.array("tip_rad")
    return ClosedLoopComparison(
        float_run=float_run,
        fixed_run=fixed_run,
        step_amplitude_rad=step_amplitude_rad,
        tip_diff_rad=diff,
        tip_rad=ErrorStats.of(diff),
        tip_rel=ErrorStats.of(diff / step_amplitude_rad),
        weight_diff_norm=np.linalg.norm(fixed_run.weights - float_run.weights, axis=1),
        sensitivity_rel=tip_rel(sensitivity, float_run, step_amplitude_rad),
    )


# -- 4. word-length sweep -------------------------------------------------------------------
def formats_with(name: str, bits: int, base: FixedFormats) -> FixedFormats:
    """``base`` with ``name`` set to ``bits`` (weights: the master kept ``MASTER_GUARD_BITS`` finer).

    ``ValueError`` (from ``FixedFormats``) when the combination is not allowed.
    """
    if name not in SWEEP_FIELDS:
        raise ValueError(f"sweep field {name!r} is not allowed; choose one of {', '.join(SWEEP_FIELDS)}")
    if name == "weight_frac_bits":
        return dataclasses.replace(base, weight_frac_bits=bits, master_frac_bits=bits + MASTER_GUARD_BITS)
    return dataclasses.replace(base, signal_frac_bits=bits)


@dataclass(frozen=True)
class SweepReference:
    """The float side of the sweep over its duration: what each fixed point is scored against.

    tip_rad: float closed-loop tip angle per period. config, weights: its controller
    configuration and initial weights. measurements: what it saw (replayed open loop into
    each fixed point). torque_q15: the float's own replay of them, learning on.
    """

    step_amplitude_rad: float
    tip_rad: np.ndarray
    config: ControllerConfig
    weights: Weights
    measurements: list[Measurement]
    torque_q15: np.ndarray


def sweep_reference(float_run: LoopRun, periods: int, step_amplitude_rad: float) -> SweepReference:
    """The first ``periods`` of ``float_run`` as a ``SweepReference``."""
    config = prepare(float_run.settings).config
    measurements = recorded_measurements(float_run.trajectory, config.encoder_counts_per_rev)[:periods]
    torque = replay_torques_q15(FloatController(config, float_run.initial_weights.copy()), measurements)
    return SweepReference(step_amplitude_rad, float_run.trajectory.array("tip_rad")[:periods], config,
                          float_run.initial_weights, measurements, torque)


@dataclass(frozen=True)
class SweepPoint:
    """One fixed-point format of the sweep against the float run over the same duration.

    field, bits: what was varied. tip_rel: closed-loop tip difference / step amplitude (max,
    RMS). torque_lsb: open-loop torque difference on the float's measurements, learning on
    [LSB Q15]. converged, saturations: the fixed closed-loop run's. error: why the point could
    not run (else ``None``).
    """

    field: str
    bits: int
    tip_rel: ErrorStats
    torque_lsb: ErrorStats
    converged: bool | None
    saturations: int
    error: str | None = None


def sweep_point(settings: SimSettings, name: str, bits: int, reference: SweepReference) -> SweepPoint:
    """The fixed controller of ``settings`` with ``name = bits``: closed loop and open-loop replay vs ``reference``."""
    base = settings.controller_settings.get("formats", FixedFormats())
    try:
        formats = formats_with(name, bits, base)
        run = run_loop(dataclasses.replace(
            settings, controller="fixed", controller_settings=settings.controller_settings | {"formats": formats}))
        fixed = FixedController(dataclasses.replace(reference.config, formats=formats), reference.weights.copy())
    except ValueError as error:
        nan = ErrorStats(math.nan, math.nan)
        return SweepPoint(name, bits, nan, nan, False, 0, str(error))
    tip = ErrorStats.of((run.trajectory.array("tip_rad") - reference.tip_rad) / reference.step_amplitude_rad)
    torque = ErrorStats.of(replay_torques_q15(fixed, reference.measurements) - reference.torque_q15)
    return SweepPoint(name, bits, tip, torque, run.metrics.converged, run.counters["saturations"])


def smallest_bits(points: Sequence[SweepPoint], good: Callable[[SweepPoint], bool]) -> int | None:
    """Smallest ``bits`` from which every point with at least as many bits is ``good`` (``None``: none)."""
    best = None
    for point in sorted(points, key=lambda p: p.bits, reverse=True):
        if not good(point):
            break
        best = point.bits
    return best


# -- sensitivity baseline and the goal at other configurations ------------------------------
class FirstCommandKick:
    """``inner`` with its first RUN torque command moved by one LSB (Q15); otherwise the same.

    The smallest perturbation a loop can see: a single step of ``torque_limit_nm / 32768``.
    Attributes other than ``step`` are ``inner``'s.
    """

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.kicked = False

    def step(self, measurement: Measurement) -> Command:
        """``inner.step``; the first command in RUN is one LSB higher (lower at the int16 maximum)."""
        command = self.inner.step(measurement)
        if self.kicked or command.state != ControllerState.RUN:
            return command
        self.kicked = True
        return Command(command.torque_q15 + (1 if command.torque_q15 < INT16_MAX else -1), command.state)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def sensitivity_run(settings: SimSettings) -> LoopRun:
    """The float loop of ``settings`` with its first torque command one LSB off (``FirstCommandKick``).

    Float against float: how far the loop itself amplifies the smallest perturbation a Q15
    command can carry. A fixed-vs-float difference of the same size is the loop's sensitivity,
    not the arithmetic's.
    """
    return run_loop(dataclasses.replace(settings, controller="float"), kick=True)


def tip_rel(run: LoopRun, reference_run: LoopRun, step_amplitude_rad: float) -> ErrorStats:
    """Tip difference of ``run`` against ``reference_run`` relative to the step (equal lengths)."""
    diff = run.trajectory.array("tip_rad") - reference_run.trajectory.array("tip_rad")
    return ErrorStats.of(diff / step_amplitude_rad)


@dataclass(frozen=True)
class TwinCheck:
    """Float and fixed closed loops of one configuration, scored against the goal.

    name: the configuration (a paper case). tip_rel: fixed vs float tip difference / step.
    sensitivity_rel: kicked float vs float (``sensitivity_run``), same scale.
    """

    name: str
    length_m: float
    tip_rel: ErrorStats
    sensitivity_rel: ErrorStats
    float_converged: bool | None
    fixed_converged: bool | None

    @property
    def goal_met(self) -> bool:
        """RMS tip difference within the goal, and the fixed loop converged if the float one did."""
        return self.tip_rel.rms <= GOAL_RMS_TIP_DIFF_REL and (self.fixed_converged is True
                                                              or self.float_converged is not True)


def twin_check(name: str, settings: SimSettings) -> TwinCheck:
    """Run ``settings`` in float, in fixed point and as the kicked float; compare the tips."""
    float_run, fixed_run = (run_loop(dataclasses.replace(settings, controller=kind)) for kind in ("float", "fixed"))
    step = parse_reference(settings.reference).step_amplitude_rad
    sensitivity = sensitivity_run(settings)
    return TwinCheck(name, settings.plant.beam.length_m, tip_rel(fixed_run, float_run, step),
                     tip_rel(sensitivity, float_run, step), float_run.metrics.converged, fixed_run.metrics.converged)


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
    if not 2 * settings.plant.period_s <= sweep_duration_s <= settings.duration_s:
        raise ValueError(f"sweep_duration_s = {sweep_duration_s!r} is out of range; allowed "
                         f"{2 * settings.plant.period_s:g} <= sweep_duration_s <= duration_s = {settings.duration_s:g}")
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
