"""Sensor calibration from a rest phase and a small torque doublet, against the beam's model.

The experiment (``doublet_torques``): ``rest_s`` of zero torque, then ``+pulse_nm`` for ``pulse_s``,
``-pulse_nm`` for ``pulse_s`` (the hub ends near rest, its travel bounded), then ``settle_s`` of zero
torque. One row per control period: the encoder counts and strain ADC codes sampled at the start of
the period and the torque commanded for it (``CalibrationRecord``; on a real-time rig with the period each
row was sampled in, so that a dropped or late sample does not shift the model against the measurement).

What ``estimate_calibration`` takes from it (SI units, ADC counts):

- **gauge tare**: the mean reading of each gauge over the rest phase [counts]; its standard error
  from the rest phase's scatter, ``std / sqrt(n)``;
- **encoder zero**: the count at rest (the median of the rest phase) — the current position;
- **torque sign and scale**: the hub angle measured from that zero against the model's hub response
  to ``k`` times the commanded torque, delayed by ``d`` whole periods (``d`` in 0..``MAX_DELAY_PERIODS``,
  the one with the smallest residual). Without dry friction the response is linear in ``k`` and ``k``
  is the least-squares ratio; with Coulomb/static friction the model is simulated with its
  stick-slip integrator and ``|k|`` is found by a bounded scalar minimisation (``scipy.optimize``),
  its sign from the linear ratio. ``k < 0`` means the hub turned the other way: the torque sign
  is reversed. ``|k|`` is the delivered over the commanded torque (``torque_constant_scale``);
- **gauge gain and polarity**: the tare-removed strain codes against the model's strain at the fitted
  ``k`` times the nominal ``counts_per_strain``: the least-squares ratio, whose sign is the polarity
  and whose magnitude the real over the nominal slope (``StrainGauge.gain_scale``).

Standard errors come from the residuals: a ratio ``<y, m> / <m, m>`` has ``sigma / sqrt(<m, m>)``.
The model is the one the controller is designed on (``flexsim.model.build_model``, RK4 sub-steps);
an error in it (a mis-identified beam) shows as a gain error here, so a calibration is only as good
as the identified beam.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from flexsim.friction import StickSlipIntegrator
from flexsim.integrate import make_integrator
from flexsim.model import FlexibleLinkModel
from flexsim.validate import check_range

MAX_DELAY_PERIODS = 2
"""The longest command-to-hub delay [periods] the fit tries (a drive's transport and current loop)."""
TORQUE_SCALE_BOUNDS = (0.2, 5.0)
"""The |delivered / commanded torque| the friction fit searches [-]."""
MIN_TRAVEL_COUNTS = 8
"""The pulse must move the hub at least this far [encoder counts] for a torque sign to be told."""


@dataclass(frozen=True)
class DoubletPlan:
    """The experiment's timing [s] and amplitude [N*m] (``doublet_torques``)."""

    pulse_nm: float
    pulse_s: float = 0.1
    rest_s: float = 1.0
    settle_s: float = 1.0

    def __post_init__(self) -> None:
        check_range("DoubletPlan", "pulse_nm", self.pulse_nm, 1e-6, 1e3)
        check_range("DoubletPlan", "pulse_s", self.pulse_s, 1e-3, 10.0)
        check_range("DoubletPlan", "rest_s", self.rest_s, 0.05, 60.0)
        check_range("DoubletPlan", "settle_s", self.settle_s, 0.0, 60.0)

    def rest_periods(self, period_s: float) -> int:
        """Periods of the rest phase (the tare's samples)."""
        return max(2, round(self.rest_s / period_s))


def doublet_torques(plan: DoubletPlan, period_s: float) -> np.ndarray:
    """The commanded torque [N*m] of every period: rest, +pulse, -pulse, settle (at least one period each pulse)."""
    pulse = max(1, round(plan.pulse_s / period_s))
    settle = round(plan.settle_s / period_s)
    return np.concatenate((np.zeros(plan.rest_periods(period_s)), np.full(pulse, plan.pulse_nm),
                           np.full(pulse, -plan.pulse_nm), np.zeros(settle)))


@dataclass(frozen=True)
class CalibrationRecord:
    """What the experiment saw, one row per period.

    torque_nm: the torque commanded for the period [N*m], shape (n,). encoder_counts: hub encoder
    counts at the period's start, (n,). strain_adc: ADC codes, (n, gauges). rest_periods: the rows
    of the rest phase. period_s: the control period [s]. period_index: the period each row was sampled in
    (ascending; None: row n in period n). command_period_index: the first period each row's command was held
    in (>= its sample's period; None: the sample's period) — a real-time rig drops a sample now and then, or
    answers one too late for its period, and the torque commanded last then holds (``held_torques``).
    """

    torque_nm: np.ndarray
    encoder_counts: np.ndarray
    strain_adc: np.ndarray
    rest_periods: int
    period_s: float
    period_index: np.ndarray | None = None
    command_period_index: np.ndarray | None = None

    def rows(self) -> np.ndarray:
        """The period of every row."""
        return np.arange(len(self.torque_nm)) if self.period_index is None else np.asarray(self.period_index)

    def held_torques(self) -> np.ndarray:
        """The torque [N*m] held over every period from 0 to the last row's: each row's command until the next."""
        rows = self.rows()
        starts = rows if self.command_period_index is None else np.asarray(self.command_period_index)
        held = np.zeros(int(rows[-1]) + 1)
        for start, torque_nm in zip(starts, self.torque_nm):
            held[start:] = torque_nm
        return held


@dataclass(frozen=True)
class CalibrationEstimate:
    """The calibration (module docstring) and the standard error of each estimate.

    gauge_offset_counts, gauge_gain (real / nominal slope magnitude), gauge_polarity (+1 / -1):
    per gauge. encoder_zero_counts: the count at rest. torque_sign: +1 (the hub moved the
    commanded way) or -1. torque_constant_scale: |delivered / commanded torque|. delay_periods:
    the command-to-hub delay the fit chose. hub_travel_counts: the largest |hub - zero| seen.
    hub_residual_rms_counts: the RMS of the hub fit's residual after the rest phase [counts] (about 0.3 for an
    encoder's own quantisation; much more: the hub did not follow the model, or the record's timing is off).
    """

    gauge_offset_counts: tuple[float, ...]
    gauge_offset_stderr_counts: tuple[float, ...]
    gauge_gain: tuple[float, ...]
    gauge_gain_stderr: tuple[float, ...]
    gauge_polarity: tuple[int, ...]
    encoder_zero_counts: int
    torque_sign: int
    torque_constant_scale: float
    torque_constant_stderr: float
    delay_periods: int
    hub_travel_counts: int
    hub_residual_rms_counts: float


class ModelResponse:
    """The model's hub angle [rad] and strains [-] for a torque sequence, from rest (the design model's integrator)."""

    def __init__(self, model: FlexibleLinkModel, period_s: float, substep_s: float = 0.00025) -> None:
        self.model = model
        ss = model.ss
        self._rows = ss.c[[ss.output_index("hub_angle_rad"),
                           *(ss.output_index(f"strain_{i}") for i in range(len(model.gauge_xi)))]]
        self._linear = make_integrator("rk4", ss, period_s, substep_s)
        self._friction = (StickSlipIntegrator.for_model(model, period_s, substep_s)
                          if model.params.has_dry_friction else None)

    @property
    def linear(self) -> bool:
        """True when the response is linear in the torque (no dry hub friction)."""
        return self._friction is None

    def outputs(self, torques_nm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(hub angle [rad] at each period's start, shape (n,); strains, (n, gauges)) for ``torques_nm``."""
        integrator = self._linear if self._friction is None else self._friction
        states = integrator.simulate(np.zeros(self.model.ss.n_states), np.asarray(torques_nm, dtype=float))[:-1]
        out = states @ self._rows.T
        return out[:, 0], out[:, 1:]


def _ratio(measured: np.ndarray, model: np.ndarray, intercept: bool = False) -> tuple[float, float, float]:
    """Least-squares ``k`` of ``measured ~ k * model (+ b)``, its standard error (from the residual) and the residual
    sum of squares."""
    if intercept:
        measured, model = measured - measured.mean(), model - model.mean()
    energy = float(model @ model)
    if energy <= 0.0:
        return 0.0, math.inf, float(measured @ measured)
    k = float(measured @ model) / energy
    rss = float(np.sum((measured - k * model) ** 2))
    dof = max(1, measured.size - 1 - int(intercept))
    return k, math.sqrt(rss / dof) / math.sqrt(energy), rss


def _delayed(torques_nm: np.ndarray, delay: int) -> np.ndarray:
    return np.concatenate((np.zeros(delay), torques_nm[: len(torques_nm) - delay])) if delay else torques_nm


def estimate_calibration(record: CalibrationRecord, response: ModelResponse, counts_per_strain: float,
                         counts_per_rev: int) -> CalibrationEstimate:
    """The calibration of ``record`` against ``response`` (module docstring); ``counts_per_strain``: the gauges'
    nominal slope [counts per unit strain]; ``counts_per_rev``: the hub encoder's resolution.

    ``ValueError`` when the rest phase is too short or the hub did not move ``MIN_TRAVEL_COUNTS``.
    """
    rest = record.rest_periods
    strain = np.asarray(record.strain_adc, dtype=float)
    if rest < 2 or rest >= len(record.torque_nm):
        raise ValueError(f"calibration record: rest_periods = {rest} is out of range; allowed 2 <= rest_periods < "
                         f"{len(record.torque_nm)} (the record's length)")
    tare = strain[:rest].mean(axis=0)
    tare_err = strain[:rest].std(axis=0, ddof=1) / math.sqrt(rest)
    encoder = np.asarray(record.encoder_counts, dtype=np.int64)
    zero = int(np.median(encoder[:rest]))
    travel = int(np.max(np.abs(encoder - zero)))
    if travel < MIN_TRAVEL_COUNTS:
        raise ValueError(f"the torque pulse moved the hub {travel} counts; at least {MIN_TRAVEL_COUNTS} are needed to "
                         "tell the torque sign (a larger pulse_nm, or friction holds the hub)")
    hub_rad = (encoder - zero) * (2.0 * math.pi / counts_per_rev)
    rows, held = record.rows(), record.held_torques()
    fits = [_fit_torque(hub_rad, _delayed(held, d), response, rest, rows) for d in range(MAX_DELAY_PERIODS + 1)]
    delay = min(range(len(fits)), key=lambda d: fits[d][2])
    k, k_err, _ = fits[delay]
    model_strain = response.outputs(k * _delayed(held, delay))[1][rows]
    gains = [_ratio(strain[:, i] - tare[i], model_strain[:, i] * counts_per_strain)[:2] for i in range(strain.shape[1])]
    return CalibrationEstimate(
        gauge_offset_counts=tuple(float(v) for v in tare),
        gauge_offset_stderr_counts=tuple(float(v) for v in tare_err),
        gauge_gain=tuple(abs(g) for g, _ in gains),
        gauge_gain_stderr=tuple(e for _, e in gains),
        gauge_polarity=tuple(1 if g >= 0 else -1 for g, _ in gains),
        encoder_zero_counts=zero,
        torque_sign=1 if k >= 0 else -1,
        torque_constant_scale=abs(k),
        torque_constant_stderr=k_err,
        delay_periods=delay,
        hub_travel_counts=travel,
        hub_residual_rms_counts=math.sqrt(fits[delay][2] / (len(rows) - rest)) * counts_per_rev / (2.0 * math.pi),
    )


def _fit_torque(hub_rad: np.ndarray, torques_nm: np.ndarray, response: ModelResponse, rest: int,
                rows: np.ndarray) -> tuple[float, float, float]:
    """(k, its standard error, the residual sum of squares [rad^2]) of ``hub ~ model hub(k * torques) + b`` after the
    rest phase. ``b`` takes the encoder's quantisation bias once the hub moves: at rest the reading is the zero
    exactly, in motion ``floor`` reads on average half a count low plus the unknown fraction of a count the rest
    position had above its line."""
    moving = slice(rest, None)
    unit_hub = response.outputs(torques_nm)[0][rows]
    k, k_err, rss = _ratio(hub_rad[moving], unit_hub[moving], intercept=True)
    if response.linear:
        return k, k_err, rss
    sign = 1.0 if k >= 0 else -1.0

    def model_hub(scale: float) -> np.ndarray:
        return response.outputs(sign * scale * torques_nm)[0][rows][moving]

    def residual(scale: float) -> float:
        error = hub_rad[moving] - model_hub(scale)
        return float(np.sum((error - error.mean()) ** 2))

    best = minimize_scalar(residual, bounds=TORQUE_SCALE_BOUNDS, method="bounded", options={"xatol": 1e-5})
    scale = float(best.x)
    # the local slope of the response in k gives the standard error, as for the linear ratio
    step = 1e-3 * scale
    slope = (model_hub(scale + step) - model_hub(scale - step)) / (2.0 * step)
    _, slope_err, _ = _ratio(hub_rad[moving] - model_hub(scale), slope, intercept=True)
    return sign * scale, slope_err, float(best.fun)
