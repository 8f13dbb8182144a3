"""The word-length sweep: a ``FixedFormats`` field over a range of fractional bits, each point a fixed-point
closed-loop run scored against the float run over the same (possibly shorter) duration.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from firmware_model.config import ControllerConfig, FixedFormats
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import Measurement
from firmware_model.weights import Weights
from hil.core.settings import SimSettings, prepare
from hil.studies.accuracy_compare import ErrorStats, LoopRun, recorded_measurements, replay_torques_q15, run_loop

SWEEP_FIELDS = ("weight_frac_bits", "signal_frac_bits")
"""``FixedFormats`` fields the sweep can vary (activations are fixed at Q15 by the firmware)."""

MASTER_GUARD_BITS = 16
"""Sweeping the weights keeps the master this many bits finer than the forward weights (the default 40 - 24)."""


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
