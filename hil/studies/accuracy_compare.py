"""Building blocks of the fixed-point vs float comparison: error statistics, primitives, open and closed loop.

``hil.studies.accuracy`` assembles them (with ``hil.studies.accuracy_sweep``) into the report of ``flexlink accuracy``.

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

from firmware_model.config import ControllerConfig
from firmware_model.fixed import INT16_MAX
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import Command, Controller, ControllerState, Measurement
from firmware_model.tables import TableError, TanhTable, TrigTable, tanh_error_lsb, trig_error_lsb
from firmware_model.weights import Weights
from hil.core.metrics import RunMetrics, VerdictBasis, run_metrics
from hil.core.settings import SimSettings, prepare, verdict_basis
from hil.core.trajectory import Q15_ONE, Trajectory, setpoint_counts
from hil.studies.closed_loop import ClosedLoop

OPEN_LOOP_TOLERANCE_LSB = 4
"""Open-loop torque tolerance with learning on (``docs/fixed-point.md``: <= 3 LSB measured, tests allow 4)."""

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
                   controller.safety.counters(), initial, np.array(history))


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
