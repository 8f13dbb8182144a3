"""Grey-box identification of the assumed-modes model from one excitation capture.

The capture (``Capture``) holds what a drive and a gauge amplifier deliver per sample: the hub
encoder angle and the strain ADC codes of every gauge, under the closed-loop experiment of
``flexsim.excitation``. The fit simulates that same closed loop (the commander's known law on the
*simulated* hub angle; a weak collocated PD, so a model error cannot make the simulation drift
away as an open-loop rigid mode would) and adjusts, with ``scipy.optimize.least_squares``
(trust-region reflective, bounds):

- ``youngs_modulus_pa`` (EI with the measured cross-section), ``hub_inertia_kgm2``, ``tip_mass_kg``
  (unless weighed), ``modal_damping`` per mode, ``hub_friction_nms`` and ``coulomb_friction_nm``,
  the torque-constant scale (delivered / commanded torque), and per gauge the gain (real / nominal
  slope) and offset [counts].

The fit's own coordinates for the hub are ``PER_TORQUE_CONSTANT``: the hub inertia, viscous and Coulomb friction
over the torque-constant scale (what the commanded torque sees), and the scale as its logarithm. What the torque
sees at the hub is mostly those ratios, and the hub inertia alone is fixed only weakly (its ratio to the beam's own
inertia in the mode pattern): in the named values that is a narrow diagonal valley, where the trust-region steps
crawled and stopped (benchmark seed 10: hub inertia +12 % at 4x the truth's cost); here it is the scale's
coordinate alone.

Held fixed: ``length_m``, ``width_m``, ``height_m``, ``density_kgm3`` (what a ruler and a scale
give), the gear ratio and rotor inertia (the reflected rotor is not told apart from the hub), the
static-over-Coulomb ratio and Stribeck velocity of the guess (the experiment's slow moves see
breakaway only at a handful of stops), the gauge positions. Torque -> angle/strain has one
unobservable overall scale: multiplying every inertia, EI, the friction and the torque constant by
the same factor gives the same response, so without the fixed beam mass the fit has no unique
answer (``docs/identify.md``).

Search: a start from the measured FRF (``_frequency_domain_start``), then trust-region fits alternated
with a scan over two grids, the hub plane (hub inertia against, together, torque constant and friction:
the torque at the hub sees mostly their combination) and the mode plane (EI against the tip
mass: f2 against f1, a lightly damped mode between two multisine lines), where the time-domain cost has local
minima; restarted from the scan's best point while it improves the cost. A local fit ends at its first accepted step
that puts a mode's damping at its bound (the fit switched the mode off; benchmark seed 13 crawled on for 13 more
evaluations). When that search ends degenerate (so, or a fit-window NRMSE above the validation limit), it is run again
from a second start, the measured transmissibility hub angle -> strain (``_transmissibility_start``: the hub's inertia,
friction and torque constant drop out of it), and the lower cost of the two is kept.

The friction of the fit model is a time-stepping law, decided ``FRICTION_SUBSTEPS`` times per
period: the hub friction torque held over a sub-step is the one that brings the hub rate at its end to zero, capped at the sliding
friction at the sub-step's starting rate (Stribeck curve, so the static friction from rest). It is
the exact stick-slip integrator's answer whenever the hub does not reverse inside a sub-step. The time loop is
compiled (``_closed_loop``, numba): it is what the fit spends its time on (one 45-s simulation of one model 0.24 s
in numpy array operations, their per-call cost on a 6-state model, 9 ms compiled; 12 models at once 0.39 / 0.02 s).

Residuals: hub angle and every gauge's codes, each divided by its standard deviation over the fit
window; per gauge the gain, the offset at t = 0 and its linear drift are fitted. Search at ``FRICTION_SUBSTEPS``,
then a polish at ``POLISH_SUBSTEPS``. Intervals: 95 %, ``1.96 sigma`` from the HAC sandwich covariance
``(J^T J)^-1 Omega (J^T J)^-1`` (``_hac_sandwich``: Bartlett kernel over the per-sample scores, bandwidth
``HAC_BANDWIDTH_OF_TAU`` residual correlation times; the residuals of a simulation error are coloured; carried to
the named values by the delta method, ``_natural_gradient``) and the
fit model's own error: with a ``replica`` (the rig's own simulator), an ensemble of twin experiments run on it
(``_twin_ensemble_errors``: the first at the fitted values, the others at truths drawn around them; per twin the
estimate minus truth of the fit model's least squares, to first order ``_pseudo_true_shift``), whose mean square adds
to the noise variance, with the Student quantile of its Welch-Satterthwaite degrees of freedom
(``_ensemble_half_widths``); without one, ``MODEL_ERROR_OF_POLISH_SHIFT`` times the polish's shift (a Richardson
estimate of the friction law's error left at ``POLISH_SUBSTEPS``) added to ``1.96 sigma``. Validation: the held-out last part of the capture (``ExcitationPlan.validation_start``),
simulated on from t = 0 with the fitted parameters; NRMSE = RMS error / RMS of the measurement about
its mean, per channel.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np
from numba import njit
from scipy.linalg import expm
from scipy.optimize import least_squares
from scipy.signal import csd, welch
from scipy.stats import t as student_t

from flexsim.excitation import MULTISINE_PERIOD_S, ExcitationPlan
from flexsim.model import build_model
from flexsim.params import BeamParams

VALIDATION_NRMSE_LIMIT = {"hub": 0.05, "strain": 0.05}
"""The largest validation NRMSE of the hub angle and of any gauge for a model to be accepted [-]. Fits that found
the rig on the benchmark stay below 0.007 / 0.025; the local minima it met were at 0.11 / 0.27, 0.009 / 0.14 and
0.003 / 0.073 (seed 13: f2 -15 %, tip mass -33 %)."""
Z95 = 1.959964
"""Two-sided 95 % quantile of the normal distribution."""
_MAX_CORRELATION_LAG = 2000
HUB_SCALE_FACTORS = (0.6, 0.75, 0.88, 1.0, 1.14, 1.33, 1.6)
MODE_SCALE_FACTORS = (0.9, 0.95, 1.0, 1.05, 1.1)
"""EI and tip-mass factors of the mode-plane scan (a 5 % step in EI moves f2 by about 2.5 %)."""
MODE_SCAN_TIP_FLOOR_KG = 0.002
"""The tip mass the mode-plane scan scales from when the fit's is lighter [kg]."""
HUB_START_FACTORS = (0.4, 0.5, 0.63, 0.8, 1.0, 1.25, 1.6, 2.0, 2.5)
"""Hub-inertia factors of the guess's tried by the start (``_hub_inertia_from_frf``; the benchmark's rigs span
0.5-1.5x the guess)."""
HUB_SCALE_RESTARTS = 4
"""Times the local fit is restarted from a better point of the hub-scale scan at most."""
DAMPING_AT_BOUND = 0.99
"""A fitted damping ratio at this fraction of its upper bound or above marks a degenerate fit (the mode switched off)."""
FRICTION_SUBSTEPS = 4
"""Friction decisions per sample period in the fit model: the hub rate carries the modes' slope at the root, so
it reverses within a period whenever the mean rate is small (2 ms resolves 25 Hz)."""
GAUGE_GAIN_BOUNDS = (0.3, 3.0)
"""Bounds of a fitted gauge gain (real / nominal slope) [-]; a start or a scan's least-squares gain is clipped inside."""
POLISH_SUBSTEPS = 16
"""Friction decisions per period of the final local fit (the search runs at ``FRICTION_SUBSTEPS``)."""
POLISH_EVALUATIONS = 4
"""Evaluations of the final local fit at ``POLISH_SUBSTEPS``."""
MODEL_ERROR_OF_POLISH_SHIFT = 1.0 / (4.0**0.7 - 1.0)
"""The fit model's own error left after the polish, per unit of the polish's shift (Richardson): the friction law's
error falls as ``substeps**-0.7`` (strain NRMSE at the true values 10 / 5.8 / 3.7 / 2.2 % at 1 / 2 / 4 / 8 decisions
per period), so at 16 = 4 x 4 decisions what is left is the 4-to-16 shift / (4**0.7 - 1) = 0.61 of it. Added to the
noise half-width (a bias, not a random term)."""
TWINS = 6
"""Twin experiments of the intervals' model-error ensemble at most (``_twin_ensemble_errors``: the first at the fit,
the others drawn around it)."""
TWIN_CPU_BUDGET_S = 50.0
"""The fit's CPU time [s], twins included, past which no further twin is started (one more would pass it, the last
twin's cost taken as its estimate): the fit's goal is 60 s for a 60-s capture."""
TWIN_DRAW_SEED = 0
"""Seed of the ensemble's draws of the twins' truths."""
HAC_BANDWIDTH_OF_TAU = 5.0
"""Bartlett bandwidth of the HAC covariance in residual correlation times: the kernel's relative bias on an AR(1)-like
score is about tau / (2 bandwidth), 10 % here."""


@dataclass(frozen=True)
class Capture:
    """One experiment as the sensors saw it (SI; codes as the ADC gives them).

    plan: the experiment. hub_angle_rad: encoder angle per sample (counts times the resolution, half
    a count added: the encoder floors). strain_counts: shape (samples, gauges). torque_nm: the
    commanded torque per sample (as logged). samples: samples before the envelope tripped (all of
    them when it did not). counts_per_strain: the gauges' nominal slope. gauge_xi: gauge positions.
    torque_limit_nm: the drive's limit.
    """

    plan: ExcitationPlan
    hub_angle_rad: np.ndarray
    strain_counts: np.ndarray
    torque_nm: np.ndarray
    samples: int
    counts_per_strain: float
    gauge_xi: tuple[float, ...]

    @property
    def gauges(self) -> int:
        """Number of gauges."""
        return self.strain_counts.shape[1]


@dataclass(frozen=True)
class Estimate:
    """One fitted value and its 95 % interval half-width (same unit); ``fixed`` when held, not fitted."""

    value: float
    half_width: float
    fixed: bool = False

    def covers(self, truth: float) -> bool:
        """True when ``truth`` lies inside the interval."""
        return bool(abs(truth - self.value) <= self.half_width)


@dataclass
class FitResult:
    """What the fit found and how well it predicts the held-out data.

    beam: the identified beam. estimates: name -> Estimate (BeamParams field names, ``modal_damping_i``,
    ``torque_constant_scale``, ``gauge_gain_i``, ``gauge_offset_counts_i``). frequencies: f1..fn [Hz]
    with intervals. nrmse_fit / nrmse_validation: {"hub": x, "strain_i": y}. passed / reason: the
    validation verdict. fit_time_s / fit_cpu_s: wall / CPU time of the fit [s] (the CPU time is the one a
    loaded host does not inflate). predicted_hub_rad and
    predicted_strain_counts: the fitted model's outputs over the capture. noise_sigma / model_error_samples: the
    intervals' two terms by name (``estimates``' and f1..fn): the HAC standard deviation, and the twins' estimate minus
    truth (one entry per twin run; none without a replica).
    """

    beam: BeamParams
    estimates: dict[str, Estimate]
    frequencies: list[Estimate]
    nrmse_fit: dict[str, float]
    nrmse_validation: dict[str, float]
    passed: bool
    reason: str
    fit_time_s: float
    fit_cpu_s: float
    evaluations: int
    correlation_time_samples: float
    predicted_hub_rad: np.ndarray = field(repr=False)
    predicted_strain_counts: np.ndarray = field(repr=False)
    noise_sigma: dict[str, float] = field(default_factory=dict, repr=False)
    model_error_samples: dict[str, tuple[float, ...]] = field(default_factory=dict, repr=False)

    @property
    def torque_constant_scale(self) -> float:
        """Delivered / commanded torque [-]."""
        return self.estimates["torque_constant_scale"].value


PER_TORQUE_CONSTANT = ("hub_inertia_kgm2", "hub_friction_nms", "coulomb_friction_nm")
"""Fitted values carried per unit torque-constant scale (what the commanded torque sees at the hub: its inertia,
viscous and Coulomb friction); the fit's own coordinate for them is the value over the scale, and the scale's is its
logarithm, so the flat valley of the hub plane (all four scaled together) is one coordinate, not a diagonal."""


@dataclass(frozen=True)
class _Layout:
    """The dynamic parameter vector: names, which are log-scaled, bounds (internal units: a ``PER_TORQUE_CONSTANT``
    value over the torque-constant scale, that scale as its logarithm)."""

    names: tuple[str, ...]
    log: tuple[bool, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]


def _layout(guess: BeamParams, fit_tip_mass: bool) -> _Layout:
    rows = [("youngs_modulus_pa", True, math.log(1e6), math.log(1e12)),
            ("hub_inertia_kgm2", True, math.log(1e-6), math.log(1e3))]
    if fit_tip_mass:
        rows.append(("tip_mass_kg", False, 0.0, 10.0))
    rows += [(f"modal_damping_{i + 1}", False, 0.0, 0.3) for i in range(guess.n_modes)]
    rows += [("hub_friction_nms", False, 0.0, 10.0), ("coulomb_friction_nm", False, 0.0, 100.0),
             ("torque_constant_scale", True, math.log(0.5), math.log(2.0))]
    names, log, lower, upper = zip(*rows)
    return _Layout(names, log, lower, upper)


def _natural(layout: _Layout, p: np.ndarray) -> dict[str, float]:
    """The fit's internal vector ``p`` as values by name (SI; ``_Layout``)."""
    values = {name: float(math.exp(v) if lg else v) for name, lg, v in zip(layout.names, layout.log, p)}
    scale = values["torque_constant_scale"]
    return values | {name: values[name] * scale for name in PER_TORQUE_CONSTANT}


def _internal(layout: _Layout, values: dict[str, float]) -> np.ndarray:
    """The inverse of ``_natural``: the internal vector of values by name."""
    scale = values["torque_constant_scale"]
    per = {name: values[name] / scale if name in PER_TORQUE_CONSTANT else values[name] for name in layout.names}
    return np.array([math.log(per[name]) if lg else per[name] for name, lg in zip(layout.names, layout.log)])


def _natural_gradient(layout: _Layout, p: np.ndarray) -> np.ndarray:
    """d natural value / d internal coordinate, shape (names, names) (rows in ``layout.names`` order)."""
    values = _natural(layout, p)
    gradient = np.zeros((len(p), len(p)))
    k = layout.names.index("torque_constant_scale")
    for i, (name, lg) in enumerate(zip(layout.names, layout.log)):
        gradient[i, i] = values[name] if lg else (values["torque_constant_scale"] if name in PER_TORQUE_CONSTANT else 1.0)
        if name in PER_TORQUE_CONSTANT:
            gradient[i, k] = values[name]
    return gradient


def _beam_of(guess: BeamParams, values: dict[str, float]) -> BeamParams:
    """``guess`` with the dynamic values; static friction keeps the guess's ratio to Coulomb."""
    ratio = guess.static_friction_nm / guess.coulomb_friction_nm if guess.coulomb_friction_nm > 0 else 1.0
    damping = tuple(values[f"modal_damping_{i + 1}"] for i in range(guess.n_modes))
    coulomb = values["coulomb_friction_nm"]
    return replace(guess, youngs_modulus_pa=values["youngs_modulus_pa"], hub_inertia_kgm2=values["hub_inertia_kgm2"],
                   tip_mass_kg=values.get("tip_mass_kg", guess.tip_mass_kg), modal_damping=damping,
                   hub_friction_nms=values["hub_friction_nms"], coulomb_friction_nm=coulomb,
                   static_friction_nm=coulomb * ratio)


def simulate_capture(beams: list[BeamParams], torque_scales: np.ndarray, plan: ExcitationPlan,
                     gauge_xi: tuple[float, ...], samples: int,
                     substeps: int = FRICTION_SUBSTEPS) -> tuple[np.ndarray, np.ndarray]:
    """The experiment's closed loop on each beam at once: hub angle [rad] (P, samples), strain [-] (P, samples, G).

    torque_scales: delivered / commanded torque per beam. Friction: the time-stepping law of the
    module docstring, decided ``substeps`` times per period; the Stribeck curve of each beam's own fields.
    """
    mats = [_discrete_cached(b.youngs_modulus_pa, b.hub_inertia_kgm2, b.tip_mass_kg, b.damping_ratios,
                             b.hub_friction_nms, replace(b, youngs_modulus_pa=1e9, hub_inertia_kgm2=1e-3, tip_mass_kg=0.0,
                                                         modal_damping=0.0, hub_friction_nms=0.0, coulomb_friction_nm=0.0,
                                                         static_friction_nm=0.0), gauge_xi, plan.period_s / substeps)
            for b in beams]
    phi = np.array([m[0] for m in mats])
    gamma_u = np.array([m[1] for m in mats]) * torque_scales[:, None]
    gamma_f = np.array([m[2] for m in mats])
    hub_c = np.array([m[3] for m in mats])
    rate_c = np.array([m[4] for m in mats])
    strain_c = np.array([m[5] for m in mats])
    # One product per sub-step gives the free state and its hub rate: [Phi^T | Phi^T c^T], the drive likewise.
    step_map = np.concatenate((np.transpose(phi, (0, 2, 1)), np.einsum("pj,pji->pi", rate_c, phi)[:, :, None]), axis=2)
    drive_map = np.concatenate((gamma_u, np.einsum("pi,pi->p", rate_c, gamma_u)[:, None]), axis=1)
    authority = np.einsum("pi,pi->p", rate_c, gamma_f)
    coulomb = np.array([b.coulomb_friction_nm for b in beams])
    extra = np.array([b.static_friction_nm - b.coulomb_friction_nm for b in beams])
    neg_inv_stribeck2 = np.array([-1.0 / b.stribeck_velocity_rad_s**2 for b in beams])
    contiguous = [np.ascontiguousarray(a) for a in (step_map, drive_map, gamma_f, hub_c)]
    hub, states = _closed_loop(*contiguous, -1.0 / authority, coulomb, extra, neg_inv_stribeck2, plan.feedforward_nm(),
                               plan.kp_nm_rad, plan.kd_nms_rad, plan.torque_limit_nm, plan.period_s, samples, substeps)
    strain = np.einsum("pgi,pki->pkg", strain_c, states)
    return hub, strain


@njit(cache=True)
def _closed_loop(step_map: np.ndarray, drive_map: np.ndarray, gamma_f: np.ndarray, hub_c: np.ndarray,
                 neg_inv_authority: np.ndarray, coulomb: np.ndarray, extra: np.ndarray, neg_inv_stribeck2: np.ndarray,
                 feedforward: np.ndarray, kp: float, kd: float, torque_limit_nm: float, period_s: float, samples: int,
                 substeps: int) -> tuple[np.ndarray, np.ndarray]:
    """``simulate_capture``'s time loop, compiled (numba): per beam p the state (P, samples, n) at each sample's start
    and the hub angle (P, samples). step_map (P, n, n + 1): ``[Phi^T | Phi^T c_rate^T]`` of one sub-step; drive_map
    (P, n + 1): the drive column and its hub rate per commanded N*m; gamma_f (P, n): the friction column per N*m;
    hub_c (P, n): the hub-angle row. The commander's law is ``excitation.commanded_torque_nm`` (feedforward - kp
    angle - kd rate, clipped to the limit; the rate a one-sample difference of the simulated angle, 0 at the first)."""
    count, n = gamma_f.shape
    hub = np.empty((count, samples))
    states = np.empty((count, samples, n))
    x = np.empty(n)
    free = np.empty(n + 1)
    for p in range(count):
        x[:] = 0.0
        previous = 0.0
        start_rate = 0.0
        for k in range(samples):
            angle = 0.0
            for i in range(n):
                angle += x[i] * hub_c[p, i]
                states[p, k, i] = x[i]
            hub[p, k] = angle
            rate = (angle - previous) / period_s if k else 0.0 * angle
            previous = angle
            torque = min(max(feedforward[k] - kp * angle - kd * rate, -torque_limit_nm), torque_limit_nm)
            for _ in range(substeps):
                for j in range(n + 1):
                    total = 0.0
                    for i in range(n):
                        total += x[i] * step_map[p, i, j]
                    free[j] = total + drive_map[p, j] * torque
                end_rate = free[n]
                cap = coulomb[p] + extra[p] * math.exp(neg_inv_stribeck2[p] * start_rate * start_rate)
                friction = max(min(end_rate * neg_inv_authority[p], cap), -cap)
                for i in range(n):
                    x[i] = free[i] + gamma_f[p, i] * friction
                start_rate = end_rate - friction / neg_inv_authority[p]
    return hub, states


@lru_cache(maxsize=256)
def _discrete_cached(youngs_modulus_pa: float, hub_inertia_kgm2: float, tip_mass_kg: float, damping: tuple[float, ...],
                     hub_friction_nms: float, rest: BeamParams, gauge_xi: tuple[float, ...], period_s: float):
    """``_discrete`` of ``rest`` with the fitted linear fields (a Jacobian column of the friction or the torque
    constant reuses the base model)."""
    beam = replace(rest, youngs_modulus_pa=youngs_modulus_pa, hub_inertia_kgm2=hub_inertia_kgm2, tip_mass_kg=tip_mass_kg,
                   modal_damping=damping, hub_friction_nms=hub_friction_nms)
    return _discrete(beam, gauge_xi, period_s)


def _discrete(beam: BeamParams, gauge_xi: tuple[float, ...], period_s: float):
    """(Phi, Gamma per drive N*m, Gamma per hub N*m of friction, hub-angle row, hub-rate row, strain rows)."""
    model = build_model(beam, gauge_xi=gauge_xi)
    ss = model.ss
    n = ss.n_states
    size = n // 2
    friction_column = np.concatenate((np.zeros(size), np.linalg.solve(model.mass_matrix, model.input_vector)))
    block = np.zeros((n + 2, n + 2))
    block[:n, :n] = ss.a
    block[:n, n] = ss.b[:, 0]
    block[:n, n + 1] = friction_column
    m = expm(block * period_s)
    hub_c = ss.c[ss.output_index("hub_angle_rad")]
    rate_c = np.concatenate((np.zeros(size), model.hub_row))
    strain_c = ss.c[[ss.output_index(f"strain_{i}") for i in range(len(gauge_xi))]]
    return m[:n, :n], m[:n, n], m[:n, n + 1], hub_c, rate_c, strain_c


def _nrmse(measured: np.ndarray, predicted: np.ndarray) -> float:
    spread = float(np.sqrt(np.mean((measured - np.mean(measured)) ** 2)))
    return float(np.sqrt(np.mean((measured - predicted) ** 2)) / max(spread, 1e-300))


Replica = Callable[[BeamParams, float, ExcitationPlan, int], Capture]
"""``identify``'s twin experiment: ``replica(beam, torque_constant_scale, plan, samples)`` runs the first ``samples``
periods of ``plan`` on the rig's own simulator (its exact stick-slip integrator, encoder, drive quantisation and
actuator) with the fitted beam and torque-constant scale, and returns the capture its sensors give with **ideal
gauges**: unit gain, zero offset and drift, no noise (the ADC's rounding kept); ``_twin_difference`` applies the
fitted gauge gains, offsets and drifts. ``hil.rig.identify.replica_of`` builds one from a ``PlantConfig``."""


def _twin_difference(capture: Capture, twin: Capture, fit_end: int, gains: np.ndarray, offsets: np.ndarray,
                     drifts: np.ndarray, hub_scale: float, strain_scale: np.ndarray) -> np.ndarray:
    """(twin data - measured data) over the fit window, stacked and scaled like ``identify``'s residuals (hub angle,
    then each gauge; the twin's ideal-gauge codes [counts] taken through the fitted gain, offset at t = 0 and drift):
    added to the residuals at the fitted point it gives the residuals of the same model against the twin."""
    time_s = np.arange(fit_end) * capture.plan.period_s
    parts = [(twin.hub_angle_rad[:fit_end] - capture.hub_angle_rad[:fit_end]) / hub_scale]
    for g in range(capture.gauges):
        twin_counts = gains[g] * twin.strain_counts[:fit_end, g] + offsets[g] + drifts[g] * time_s
        parts.append((twin_counts - capture.strain_counts[:fit_end, g]) / strain_scale[g])
    return np.concatenate(parts)


def _pseudo_true_shift(jacobian: np.ndarray, twin_residual: np.ndarray) -> np.ndarray:
    """The fit model's own error at the fitted point ``x``, as a shift of the fit's vector: the Gauss-Newton step
    ``-(J^T J)^-1 J^T r*`` of the fit to the twin capture (``r*``: the fit model's residuals at ``x`` against the twin,
    whose true values are ``x``), i.e. where the fit model's least squares puts a rig whose truth is ``x``: estimate
    minus truth to first order. (``J``: the residuals' Jacobian at ``x``, d residual / d vector.)"""
    return -np.linalg.lstsq(jacobian, twin_residual, rcond=None)[0]


def _twin_ensemble_errors(jacobian: np.ndarray, x: np.ndarray, covariance: np.ndarray,
                          twin_residual: Callable[[np.ndarray], np.ndarray | None],
                          named: Callable[[np.ndarray], np.ndarray], bounds: tuple[np.ndarray, np.ndarray], twins: int,
                          cpu_s: Callable[[], float], budget_s: float = TWIN_CPU_BUDGET_S) -> np.ndarray:
    """The fit model's error on an ensemble of twin experiments: per twin the estimate minus the twin's truth, in the
    quantities of ``named``, shape (twins run, quantities).

    The first twin's truth is the fit ``x``; the others' dynamic part (the first ``len(covariance)`` coordinates) is
    drawn from N(x, covariance + e0 e0^T), the noise covariance plus the first twin's shift e0 (where the truth
    plausibly lies; the model error is not a smooth function of it: the stick-slip events move with the values), the
    gauges' terms at ``x``'s. A twin's estimate is ``x`` plus the Gauss-Newton step to it (``_pseudo_true_shift`` on
    ``twin_residual(truth)``, the fit model's residuals at ``x`` against it), clipped to ``bounds`` (the bounded fit
    stops at a bound: a viscous friction at 0). Up to ``twins`` twins, each started only while ``cpu_s()`` (the fit's CPU
    so far [s]) plus the last twin's cost stays within ``budget_s``; a twin the envelope stopped (None) is left
    out. Draws from ``TWIN_DRAW_SEED``: the same fit gives the same intervals."""
    dyn = len(covariance)
    lower, upper = bounds
    rng = np.random.default_rng(TWIN_DRAW_SEED)
    spread = covariance
    errors, cost = [], 0.0
    for k in range(twins):
        if k and cpu_s() + cost > budget_s:
            break
        started = cpu_s()
        truth = x.copy()
        if k:
            eigenvalues, vectors = np.linalg.eigh(0.5 * (spread + spread.T))
            draw = vectors @ (np.sqrt(np.clip(eigenvalues, 0.0, None)) * rng.standard_normal(dyn))
            truth[:dyn] = np.clip(x[:dyn] + draw, lower[:dyn], upper[:dyn])
        residual = twin_residual(truth[:dyn])
        cost = cpu_s() - started
        if residual is None:
            continue
        estimate = np.clip(x + _pseudo_true_shift(jacobian, residual), lower, upper)
        errors.append(named(estimate) - named(truth))
        if not k:
            shift = estimate[:dyn] - x[:dyn]
            spread = covariance + np.outer(shift, shift)
    return np.array(errors).reshape(len(errors), -1)


def _ensemble_half_widths(noise_sigma: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """95 % half-widths of quantities with noise standard deviation ``noise_sigma`` and model-error samples ``errors``
    (K rows, ``_twin_ensemble_errors``): ``t(0.975, nu) sqrt(sigma^2 + m)``, ``m`` the samples' mean square (the model
    error's second moment about zero: its bias and its spread; independent of the noise, so the variances add) and
    ``nu`` the Welch-Satterthwaite degrees of freedom of that sum (sigma^2 known, m a mean of K squares:
    ``nu = (sigma^2 + m)^2 K / m^2``), the Student quantile that a variance estimated from K samples calls for."""
    mean_square = np.mean(errors**2, axis=0)
    variance = noise_sigma**2 + mean_square
    dof = np.full(variance.shape, np.inf)
    estimated = mean_square > 0.0
    dof[estimated] = variance[estimated] ** 2 * len(errors) / mean_square[estimated] ** 2
    return student_t.ppf(0.975, dof) * np.sqrt(variance)


def _hac_sandwich(jacobian: np.ndarray, residual: np.ndarray, samples: int, channels: int, bandwidth: int) -> np.ndarray:
    """Parameter covariance robust to correlated residuals (heteroscedasticity and autocorrelation consistent):
    ``B^-1 Omega B^-1`` with ``B = J^T J`` and ``Omega`` the Bartlett-kernel (Newey-West) long-run covariance of the
    per-sample scores ``s_t = sum_channels J_t^T r_t``, lags up to ``bandwidth`` samples, computed as overlapping
    batch means: ``Omega = n / W sum_t b_t b_t^T / (bandwidth + 1)`` over the W window sums ``b_t`` of
    ``bandwidth + 1`` consecutive scores, n samples (positive semi-definite by construction; unlike disjoint blocks it stays full rank when the
    window is long against the capture)."""
    k = jacobian.shape[1]
    scores = np.zeros((samples, k))
    for c in range(channels):
        rows = slice(c * samples, (c + 1) * samples)
        scores += jacobian[rows] * residual[rows, None]
    width = int(min(max(bandwidth, 0), samples - 1)) + 1
    cumulative = np.vstack((np.zeros((1, k)), np.cumsum(scores, axis=0)))
    windows = cumulative[width:] - cumulative[:-width]
    meat = windows.T @ windows / width * samples / len(windows)
    bread = np.linalg.pinv(jacobian.T @ jacobian)
    return bread @ meat @ bread


def _correlation_time(residuals: np.ndarray) -> float:
    """Integrated autocorrelation time [samples] of one residual series (sum up to the first lag below 0.05)."""
    r = residuals - residuals.mean()
    n = len(r)
    spectrum = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[: min(n, _MAX_CORRELATION_LAG)]
    acf /= acf[0]
    below = np.nonzero(acf < 0.05)[0]
    stop = int(below[0]) if len(below) else len(acf)
    return float(max(1.0, 1.0 + 2.0 * np.sum(acf[1:stop])))


def identify(capture: Capture, guess: BeamParams, fit_tip_mass: bool = True, max_evaluations: int = 60,
             replica: Replica | None = None, twins: int = TWINS,
             twin_cpu_budget_s: float = TWIN_CPU_BUDGET_S) -> FitResult:
    """Fit the model to ``capture`` starting from ``guess`` (module docstring); never raises on a poor fit,
    the verdict is ``FitResult.passed`` / ``reason``. ``replica``: the rig's own simulator (``Replica``), whose twin
    captures (up to ``twins``, started while the fit's CPU time stays within ``twin_cpu_budget_s`` [s],
    ``_twin_ensemble_errors``) measure the fit model's error for the intervals
    (``_ensemble_half_widths``); without it (or when no twin reaches the fit window's end) the model error is the
    polish-shift estimate, added to ``1.96 sigma``. The point estimates do not depend on either."""
    started = time.perf_counter()
    cpu_started = time.process_time()
    plan = capture.plan
    layout = _layout(guess, fit_tip_mass)
    gauges = capture.gauges
    fit_end = min(plan.validation_start, capture.samples)
    measured_hub = capture.hub_angle_rad[:fit_end]
    measured_strain = capture.strain_counts[:fit_end].astype(float)
    hub_scale = float(np.std(measured_hub)) or 1.0
    strain_scale = np.maximum(np.std(measured_strain, axis=0), 1.0)
    cps = capture.counts_per_strain

    def beams_of(vectors: np.ndarray) -> tuple[list[BeamParams], np.ndarray]:
        values = [_natural(layout, v) for v in vectors]
        return [_beam_of(guess, v) for v in values], np.array([v["torque_constant_scale"] for v in values])

    level = {"substeps": FRICTION_SUBSTEPS}

    def run(vectors: np.ndarray, samples: int) -> tuple[np.ndarray, np.ndarray]:
        beams, scales = beams_of(vectors)
        return simulate_capture(beams, scales, plan, capture.gauge_xi, samples, level["substeps"])

    time_s = np.arange(fit_end) * plan.period_s

    def gauge_ls(strain: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gain, offset at t = 0 and offset drift of each gauge by linear least squares on the simulated strain."""
        gains, offsets, drifts = np.ones(gauges), np.zeros(gauges), np.zeros(gauges)
        for g in range(gauges):
            design = np.column_stack((cps * strain[:, g], np.ones(fit_end), time_s))
            (gains[g], offsets[g], drifts[g]), *_ = np.linalg.lstsq(design, measured_strain[:, g], rcond=None)
        return gains, offsets, drifts

    def residual(hub: np.ndarray, strain: np.ndarray, gains: np.ndarray, offsets: np.ndarray,
                 drifts: np.ndarray) -> np.ndarray:
        parts = [(measured_hub - hub) / hub_scale]
        parts += [(measured_strain[:, g] - gains[g] * cps * strain[:, g] - offsets[g] - drifts[g] * time_s)
                  / strain_scale[g] for g in range(gauges)]
        return np.concatenate(parts)

    start = {"youngs_modulus_pa": guess.youngs_modulus_pa, "hub_inertia_kgm2": guess.hub_inertia_kgm2,
             "tip_mass_kg": guess.tip_mass_kg, "hub_friction_nms": guess.hub_friction_nms,
             "coulomb_friction_nm": guess.coulomb_friction_nm, "torque_constant_scale": 1.0}
    p0 = _internal(layout, start | {f"modal_damping_{i + 1}": z for i, z in enumerate(guess.damping_ratios)})
    lower, upper = np.array(layout.lower), np.array(layout.upper)
    p0 = np.clip(p0, lower + 1e-9, upper - 1e-9)
    guess_p = p0
    p0 = _frequency_domain_start(capture, guess, layout, p0)
    dyn = len(p0)
    steps = np.array([1e-3 if lg else max(1e-3 * abs(v), floor) for lg, v, floor in
                      zip(layout.log, p0, _step_floors(layout))])
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def split(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return x[:dyn], x[dyn:dyn + gauges], x[dyn + gauges:dyn + 2 * gauges], x[dyn + 2 * gauges:]

    def simulated(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = p.tobytes()
        if key not in cache:
            cache.clear()
            hub, strain = run(p[None, :], fit_end)
            cache[key] = (hub[0], strain[0])
        return cache[key]

    def fun(x: np.ndarray) -> np.ndarray:
        p, gains, offsets, drifts = split(x)
        hub, strain = simulated(p)
        return residual(hub, strain, gains, offsets, drifts)

    def jac(x: np.ndarray) -> np.ndarray:
        p, gains, offsets, drifts = split(x)
        hub, strain = simulated(p)
        base = residual(hub, strain, gains, offsets, drifts)
        h = np.where(p + steps <= upper, steps, -steps)
        shifted = p[None, :] + np.diag(h)
        hubs, strains = run(shifted, fit_end)
        columns = [(residual(hubs[i], strains[i], gains, offsets, drifts) - base) / h[i] for i in range(dyn)]
        for g in range(gauges):
            column = np.zeros_like(base)
            column[fit_end * (1 + g):fit_end * (2 + g)] = -cps * strain[:, g] / strain_scale[g]
            columns.append(column)
        for g in range(gauges):
            column = np.zeros_like(base)
            column[fit_end * (1 + g):fit_end * (2 + g)] = -1.0 / strain_scale[g]
            columns.append(column)
        for g in range(gauges):
            column = np.zeros_like(base)
            column[fit_end * (1 + g):fit_end * (2 + g)] = -time_s / strain_scale[g]
            columns.append(column)
        return np.column_stack(columns)

    bounds_lower = np.concatenate((lower, np.full(gauges, GAUGE_GAIN_BOUNDS[0]), np.full(2 * gauges, -np.inf)))
    bounds_upper = np.concatenate((upper, np.full(gauges, GAUGE_GAIN_BOUNDS[1]), np.full(2 * gauges, np.inf)))

    def with_gauges(p: np.ndarray) -> np.ndarray:
        """The full vector of the dynamic ``p`` with its least-squares gauge gains (inside their bounds), offsets, drifts."""
        gains, offsets, drifts = gauge_ls(run(p[None, :], fit_end)[1][0])
        return np.concatenate((p, np.clip(gains, GAUGE_GAIN_BOUNDS[0] + 0.01, GAUGE_GAIN_BOUNDS[1] - 0.01), offsets, drifts))

    inertia, ei = layout.names.index("hub_inertia_kgm2"), layout.names.index("youngs_modulus_pa")
    tip = layout.names.index("tip_mass_kg") if fit_tip_mass else None
    torque_constant = layout.names.index("torque_constant_scale")

    def scan(x: np.ndarray) -> np.ndarray:
        """``x`` moved to the best point of two grids, when that lowers the cost by 1 %: the hub plane (the hub inertia
        against, together, the torque constant and friction; ``HUB_SCALE_FACTORS`` each) and the mode plane (EI
        against the tip mass, ``MODE_SCALE_FACTORS``: they move f2 against f1). One batched simulation; each trial
        with its own least-squares gauge gains, offsets and drifts. The time-domain cost has local minima along these
        directions (the torque sees mostly the hub's combination; a lightly damped mode between two multisine lines)."""
        p, *sensors = split(x)
        trials = []
        for inertia_factor in HUB_SCALE_FACTORS:
            for drive_factor in HUB_SCALE_FACTORS:
                if inertia_factor == drive_factor == 1.0:
                    continue
                row = p.copy()
                row[inertia] += math.log(inertia_factor / drive_factor)  # the per-scale coordinates (_Layout)
                row[torque_constant] += math.log(drive_factor)
                trials.append(row)
        if tip is not None:
            for ei_factor in MODE_SCALE_FACTORS:
                for tip_factor in MODE_SCALE_FACTORS:
                    if ei_factor == tip_factor == 1.0:
                        continue
                    row = p.copy()
                    row[ei] += math.log(ei_factor)
                    row[tip] = max(row[tip], MODE_SCAN_TIP_FLOOR_KG) * tip_factor
                    trials.append(row)
        if not trials:
            return x
        trials = np.clip(np.array(trials), lower, upper)
        hubs, strains = run(trials, fit_end)
        fitted = [gauge_ls(st) for st in strains]
        costs = [float(np.sum(residual(h, st, *f) ** 2)) for h, st, f in zip(hubs, strains, fitted)]
        best = int(np.argmin(costs))
        if costs[best] >= 0.99 * float(np.sum(fun(x) ** 2)):
            return x
        gains, offsets, drifts = fitted[best]
        return np.concatenate((trials[best], np.clip(gains, GAUGE_GAIN_BOUNDS[0] + 0.01, GAUGE_GAIN_BOUNDS[1] - 0.01),
                               offsets, drifts))

    evaluations = 0

    damping = [i for i, name in enumerate(layout.names) if name.startswith("modal_damping_")]

    def degenerate(x: np.ndarray) -> bool:
        """True when a mode's damping sits at its bound (the fit switched the mode off) or the fit window's NRMSE of
        a channel is above its validation limit (``VALIDATION_NRMSE_LIMIT``): a local minimum, not the rig."""
        if at_damping_bound(x):
            return True
        r = fun(x)
        nrmse = [float(np.sqrt(np.mean(r[c * fit_end:(c + 1) * fit_end] ** 2))) for c in range(1 + gauges)]
        return nrmse[0] > VALIDATION_NRMSE_LIMIT["hub"] or max(nrmse[1:]) > VALIDATION_NRMSE_LIMIT["strain"]

    def at_damping_bound(x: np.ndarray) -> bool:
        return bool(np.any(x[damping] >= DAMPING_AT_BOUND * upper[damping]))

    def stop_at_damping_bound(x: np.ndarray) -> None:
        """``least_squares`` callback on each accepted step: a local fit that has switched a mode off ends there (the
        search goes on from the second start, ``degenerate``), instead of crawling on along the scale valley."""
        if at_damping_bound(x):
            raise StopIteration

    def descend(x: np.ndarray) -> np.ndarray:
        """Scan, local fit, and again while the scan finds a better point; stops at the first step of a local fit that
        puts a damping at its bound (``degenerate``)."""
        nonlocal evaluations
        x = scan(x)
        for _ in range(HUB_SCALE_RESTARTS + 1):
            solution = least_squares(fun, x, jac=jac, bounds=(bounds_lower, bounds_upper), x_scale="jac",
                                     max_nfev=max_evaluations, xtol=1e-8, ftol=1e-8, callback=stop_at_damping_bound)
            evaluations += int(solution.nfev)
            if at_damping_bound(solution.x):
                return solution.x
            x = scan(solution.x)
            if x is solution.x:
                break
        return x

    x = descend(with_gauges(p0))
    if degenerate(x):
        second = descend(with_gauges(_transmissibility_start(capture, guess, layout, guess_p)))
        x = min((x, second), key=lambda v: float(np.sum(fun(v) ** 2)))
    coarse = x
    level["substeps"] = POLISH_SUBSTEPS
    cache.clear()
    polished = least_squares(fun, x, jac=jac, bounds=(bounds_lower, bounds_upper), x_scale="jac",
                             max_nfev=POLISH_EVALUATIONS, xtol=1e-8, ftol=1e-8)
    evaluations += int(polished.nfev)
    x = polished.x
    p, gains, offsets, drifts = split(x)
    base = fun(x)
    jacobian = jac(x)
    tau = max(_correlation_time(base[i * fit_end:(i + 1) * fit_end]) for i in range(1 + gauges))
    covariance = _hac_sandwich(jacobian, base, fit_end, 1 + gauges,
                               min(int(math.ceil(HAC_BANDWIDTH_OF_TAU * tau)), fit_end // 4))
    sigma = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    values = _natural(layout, p)
    gradient = _natural_gradient(layout, p)
    natural_sigma = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", gradient, covariance[:dyn, :dyn], gradient), 0.0, None))
    frequency_sigma = _frequency_sigma(guess, layout, p, covariance[:dyn, :dyn], capture.gauge_xi)
    sensor_names = ("gauge_gain", "gauge_offset_counts", "gauge_offset_drift_counts_s")
    names = list(layout.names) + [f"{prefix}_{g}" for prefix in sensor_names for g in range(gauges)]
    names += [f"f{i + 1}" for i in range(len(frequency_sigma))]
    noise = np.concatenate((natural_sigma, sigma[dyn:], frequency_sigma))

    def named(vector: np.ndarray) -> np.ndarray:
        """The full vector as the interval's quantities: the values by name, the gauges' terms, f1..fn [Hz]."""
        natural = _natural(layout, vector[:dyn])
        return np.concatenate(([natural[name] for name in layout.names], vector[dyn:],
                               _frequencies(guess, layout, vector[:dyn], capture.gauge_xi)))

    def twin_residual(truth: np.ndarray) -> np.ndarray | None:
        """The fit model's residuals at ``x`` against the twin whose dynamic truth is ``truth`` (the gauges at the
        fit's); None when the twin's envelope stopped it before the fit window's end."""
        twin = replica(_beam_of(guess, _natural(layout, truth)), _natural(layout, truth)["torque_constant_scale"], plan,
                       fit_end)
        if twin.samples < fit_end:
            return None
        return base + _twin_difference(capture, twin, fit_end, gains, offsets, drifts, hub_scale, strain_scale)

    errors = (_twin_ensemble_errors(jacobian, x, covariance[:dyn, :dyn], twin_residual, named,
                                    (bounds_lower, bounds_upper), twins, lambda: time.process_time() - cpu_started,
                                    twin_cpu_budget_s)
              if replica is not None and twins > 0 else np.zeros((0, len(names))))
    if len(errors):
        half_widths = _ensemble_half_widths(noise, errors)
    else:
        half_widths = Z95 * noise + MODEL_ERROR_OF_POLISH_SHIFT * np.abs(named(x) - named(coarse))
    intervals = [Estimate(float(v), float(h)) for v, h in zip(named(x), half_widths)]
    split_at = len(names) - len(frequency_sigma)
    estimates = dict(zip(names[:split_at], intervals[:split_at]))
    frequencies = intervals[split_at:]
    if not fit_tip_mass:
        estimates["tip_mass_kg"] = Estimate(guess.tip_mass_kg, 0.0, fixed=True)
    beam = _beam_of(guess, values)

    hub_all, strain_all = run(p[None, :], capture.samples)
    all_time_s = np.arange(capture.samples)[:, None] * plan.period_s
    predicted_strain = gains[None, :] * cps * strain_all[0] + offsets[None, :] + drifts[None, :] * all_time_s
    fit_nrmse = _channel_nrmse(capture, hub_all[0], predicted_strain, 0, fit_end)
    validation_nrmse, passed, reason = _validate(capture, hub_all[0], predicted_strain)
    return FitResult(beam, estimates, frequencies, fit_nrmse, validation_nrmse, passed, reason,
                     time.perf_counter() - started, time.process_time() - cpu_started, evaluations, tau,
                     hub_all[0], predicted_strain, dict(zip(names, noise.tolist())),
                     {name: tuple(column.tolist()) for name, column in zip(names, errors.T)})


def measured_frf(capture: Capture) -> tuple[np.ndarray, np.ndarray]:
    """H1 estimates at the multisine lines of the fit part: (frequencies [Hz], FRF shape (1 + gauges, lines))
    from commanded torque [N*m] to hub angle [rad] and to every gauge's codes [counts]."""
    plan = capture.plan
    start, end = plan.multisine_fit_span
    end = min(end, capture.samples)
    segment = int(round(MULTISINE_PERIOD_S / plan.period_s))
    if end - start < segment:
        return np.array(plan.frequencies_hz), np.full((1 + capture.gauges, len(plan.frequencies_hz)), np.nan + 0j)
    u = capture.torque_nm[start:end]
    outputs = [capture.hub_angle_rad[start:end]] + [capture.strain_counts[start:end, g].astype(float)
                                                   for g in range(capture.gauges)]
    freqs, puu = welch(u, fs=1.0 / plan.period_s, window="hann", nperseg=segment, detrend="constant")
    bins = np.array([int(np.argmin(np.abs(freqs - f))) for f in plan.frequencies_hz])
    frf = []
    for y in outputs:
        _, puy = csd(u, y, fs=1.0 / plan.period_s, window="hann", nperseg=segment, detrend="constant")
        frf.append(puy[bins] / puu[bins])
    return freqs[bins], np.array(frf)


def model_frf(beam: BeamParams, gauge_xi: tuple[float, ...], period_s: float, frequencies_hz: np.ndarray) -> np.ndarray:
    """The sampled model's FRF from drive torque to hub angle [rad/N*m] and to strain [1/N*m], (1 + gauges, lines)."""
    phi, gamma, _, hub_c, _, strain_c = _discrete(beam, gauge_xi, period_s)
    rows = np.vstack((hub_c, strain_c))
    z = np.exp(2j * np.pi * np.asarray(frequencies_hz) * period_s)
    n = phi.shape[0]
    return np.array([rows @ np.linalg.solve(zk * np.eye(n) - phi, gamma) for zk in z]).T


def _transmissibility_misfit(measured: np.ndarray, model: np.ndarray) -> np.ndarray:
    """Complex-log misfit of the transmissibilities hub angle -> each gauge (``measured`` and ``model``: FRFs of
    shape (1 + gauges, lines), hub first), each gauge's best real gain removed (its gain, the strain slope)."""
    ratio = np.log((measured[1:] / measured[0]) / (model[1:] / model[0]))
    ok = np.isfinite(ratio)
    ratio = np.where(ok, ratio, 0.0)
    ratio = ratio - np.array([np.mean(r.real[m]) if m.any() else 0.0 for r, m in zip(ratio, ok)])[:, None]
    ratio.imag = np.angle(np.exp(1j * ratio.imag))
    return np.concatenate((ratio.real.ravel(), ratio.imag.ravel()))


TRANSMISSIBILITY_GRID = {"youngs_modulus_factors": tuple(float(f) for f in np.geomspace(0.5, 2.0, 25)),
                         "tip_mass_kg": tuple(float(m) for m in np.linspace(0.0, 0.15, 13)), "damping": 0.01}
"""The start's grid on the transmissibility: EI factors of the guess, tip masses [kg] (3x the built-in beam's
0.05 kg at most), every mode's damping ratio [-]; the best three grid points are refined by least squares."""
TRANSMISSIBILITY_REFINED = 3


def _transmissibility_start(capture: Capture, guess: BeamParams, layout: _Layout, p0: np.ndarray) -> np.ndarray:
    """The second start of the time-domain fit (``identify``), from the measured **transmissibility** hub angle -> strain (the ratio of the
    H1 FRFs from commanded torque to each, at the multisine lines): everything applied at the hub — drive torque,
    friction, the hub inertia's own reaction, the torque constant — drops out of it exactly, so it sees the beam
    alone (EI, tip mass, modal damping; its poles are the clamped-hub modes) and the hub friction cannot bias it.
    (The torque -> hub angle FRF does not: on benchmark seed 13, Coulomb 4.3 % of the limit, the friction halves its
    level at 20-50 Hz and reads as a hub inertia 1.9x the truth, f2 -0.7 %, and the time-domain search from there
    killed the second mode, zeta2 at its bound, f2 -15 %.) A grid (``TRANSMISSIBILITY_GRID``; the time-domain cost
    of a lightly damped mode has a local minimum every line spacing, the log misfit too), then least squares from
    its best points. The hub inertia stays at the guess (the search's hub-plane scan moves it), the friction is the
    torque that holds the constant-rate moves (``_friction_from_moves``), per unit torque-constant scale (the
    coordinates of ``_Layout``)."""
    freqs, measured = measured_frf(capture)
    if not np.all(np.isfinite(measured)):
        return p0
    names = list(layout.names)
    free = [names.index(n) for n in names if n in ("youngs_modulus_pa", "tip_mass_kg") or n.startswith("modal_damping_")]
    ei, tip = names.index("youngs_modulus_pa"), names.index("tip_mass_kg") if "tip_mass_kg" in names else None

    def misfit(values: np.ndarray) -> np.ndarray:
        p = p0.copy()
        p[free] = values
        beam = _beam_of(guess, _natural(layout, p))
        return _transmissibility_misfit(measured, model_frf(beam, capture.gauge_xi, capture.plan.period_s, freqs))

    grid = []
    for e_factor in TRANSMISSIBILITY_GRID["youngs_modulus_factors"]:
        for tip_mass_kg in (TRANSMISSIBILITY_GRID["tip_mass_kg"] if tip is not None else (None,)):
            trial = p0.copy()
            trial[ei] += math.log(e_factor)
            if tip is not None:
                trial[tip] = tip_mass_kg
            for i in free:
                if names[i].startswith("modal_damping_"):
                    trial[i] = TRANSMISSIBILITY_GRID["damping"]
            trial = trial[free]
            grid.append((float(np.sum(misfit(trial) ** 2)), trial))
    grid.sort(key=lambda row: row[0])
    lower, upper = np.array(layout.lower)[free], np.array(layout.upper)[free]
    refined = [least_squares(misfit, np.clip(trial, lower, upper), bounds=(lower, upper), x_scale="jac", max_nfev=200)
               for _, trial in grid[:TRANSMISSIBILITY_REFINED]]
    best = min(refined, key=lambda solution: solution.cost)
    p = p0.copy()
    p[free] = best.x
    for i in free:
        if names[i].startswith("modal_damping_"):
            p[i] = p0[i]  # the damping fitted with EI and the tip mass, then left at the guess (see the docstring)
    p = _hub_inertia_from_frf(capture, guess, layout, p, freqs, measured)
    viscous, coulomb = _friction_from_moves(capture)
    for name, value in (("hub_friction_nms", viscous * guess.gear_ratio), ("coulomb_friction_nm", coulomb * guess.gear_ratio)):
        i = names.index(name)
        p[i] = float(np.clip(value, layout.lower[i], layout.upper[i]))
    return p


def _frf_misfit(measured: np.ndarray, model: np.ndarray) -> np.ndarray:
    """Complex-log misfit of the FRFs from commanded torque (hub angle, each gauge) with each channel's best real
    gain removed (the torque constant, the gauge gains)."""
    ratio = np.log(measured / model)
    ok = np.isfinite(ratio)
    ratio = np.where(ok, ratio, 0.0)
    ratio = ratio - np.array([np.mean(r.real[m]) if m.any() else 0.0 for r, m in zip(ratio, ok)])[:, None]
    ratio.imag = np.angle(np.exp(1j * ratio.imag))
    return np.concatenate((ratio.real.ravel(), ratio.imag.ravel()))


def _hub_inertia_from_frf(capture: Capture, guess: BeamParams, layout: _Layout, p: np.ndarray, freqs: np.ndarray,
                          measured: np.ndarray) -> np.ndarray:
    """``p`` with the hub inertia that best fits the FRFs from commanded torque (``_frf_misfit``) with the beam of
    ``p`` held: the best of ``HUB_START_FACTORS`` times its value, then a one-parameter least-squares fit. The hub
    friction biases these FRFs (it reads as damping and mass at the hub), so this is only a start; the search's
    hub-plane scan and local fits move it."""
    i = layout.names.index("hub_inertia_kgm2")

    def misfit(value: np.ndarray) -> np.ndarray:
        trial = p.copy()
        trial[i] = value[0]
        beam = _beam_of(guess, _natural(layout, trial))
        return _frf_misfit(measured, model_frf(beam, capture.gauge_xi, capture.plan.period_s, freqs))

    starts = [p[i] + math.log(f) for f in HUB_START_FACTORS]
    best = min(starts, key=lambda v: float(np.sum(misfit(np.array([v])) ** 2)))
    solution = least_squares(misfit, [best], bounds=([best - math.log(2.0)], [best + math.log(2.0)]), max_nfev=30)
    out = p.copy()
    out[i] = float(solution.x[0])
    return out


def _frequency_domain_start(capture: Capture, guess: BeamParams, layout: _Layout, p0: np.ndarray) -> np.ndarray:
    """A start for the time-domain fit from the measured FRF: the best of a grid over EI, hub inertia and tip
    mass (the time-domain cost of a lightly damped mode has a local minimum every line spacing), then a local
    least-squares fit of the three on the FRF. The damping stays at the guess: friction damps the measured FRF
    at the hub, which would read as modal damping. The friction: the torque that holds the constant-rate moves
    (``_friction_from_moves``), per unit torque-constant scale (the coordinates of ``_Layout``)."""
    freqs, measured = measured_frf(capture)
    if not np.all(np.isfinite(measured)):
        return p0
    names = list(layout.names)
    free = [names.index(n) for n in ("youngs_modulus_pa", "hub_inertia_kgm2", "tip_mass_kg") if n in names]

    def misfit(values: np.ndarray) -> np.ndarray:
        p = p0.copy()
        p[free] = values
        beam = _beam_of(guess, _natural(layout, p))
        return _frf_misfit(measured, model_frf(beam, capture.gauge_xi, capture.plan.period_s, freqs))

    best, best_cost = p0[free], np.inf
    tip_grid = ([0.0, 0.25, 0.5, 1.0, 2.0, 3.0] if "tip_mass_kg" in names else [None])
    for e_factor in np.geomspace(0.5, 2.0, 13):
        for j_factor in (0.4, 0.7, 1.0, 1.4, 2.0):
            for tip in tip_grid:
                trial = p0[free].copy()
                trial[0] += math.log(e_factor)
                trial[1] += math.log(j_factor)
                if tip is not None:
                    trial[2] = tip * max(guess.tip_mass_kg, 0.01)
                cost = float(np.sum(misfit(trial) ** 2))
                if cost < best_cost:
                    best, best_cost = trial, cost
    lower, upper = np.array(layout.lower)[free], np.array(layout.upper)[free]
    refined = least_squares(misfit, np.clip(best, lower, upper), bounds=(lower, upper), x_scale="jac", max_nfev=200)
    p = p0.copy()
    p[free] = refined.x
    viscous, coulomb = _friction_from_moves(capture)
    for name, value in (("hub_friction_nms", viscous * guess.gear_ratio), ("coulomb_friction_nm", coulomb * guess.gear_ratio)):
        i = names.index(name)
        p[i] = float(np.clip(value, layout.lower[i], layout.upper[i]))
    return p


def _friction_from_moves(capture: Capture) -> tuple[float, float]:
    """(viscous [N*m*s/rad], Coulomb [N*m]) per unit delivered torque from the friction moves: at a constant hub
    rate w the commanded torque holds ``b w + Tc sign(w)`` (least squares over the samples at least 1 s into a
    constant-rate leg, the hub rate from a 10-sample difference); (0, 0) without such samples."""
    plan = capture.plan
    _, rate, _ = plan.schedule()
    end = min(int(round(0.25 * plan.samples)), capture.samples)
    settle = int(round(1.0 / plan.period_s))
    steady = np.zeros(end, dtype=bool)
    run = 0
    for i in range(end):
        run = run + 1 if i and rate[i] != 0.0 and rate[i] == rate[i - 1] else 0
        steady[i] = run >= settle
    span = 10
    rows = np.nonzero(steady[span:end - span])[0] + span
    if len(rows) < 20:
        return 0.0, 0.0
    w = (capture.hub_angle_rad[rows + span] - capture.hub_angle_rad[rows - span]) / (2 * span * plan.period_s)
    design = np.column_stack((w, np.sign(w)))
    (viscous, coulomb), *_ = np.linalg.lstsq(design, capture.torque_nm[rows], rcond=None)
    return max(float(viscous), 0.0), max(float(coulomb), 0.0)


def _step_floors(layout: _Layout) -> list[float]:
    """Finite-difference step floors of the linear parameters (their natural units)."""
    floors = {"tip_mass_kg": 2e-4, "hub_friction_nms": 1e-4, "coulomb_friction_nm": 5e-4, "torque_constant_scale": 1e-3}
    return [floors.get(name, 2e-4) for name in layout.names]


def _channel_nrmse(capture: Capture, hub: np.ndarray, strain: np.ndarray, start: int, end: int) -> dict[str, float]:
    out = {"hub": _nrmse(capture.hub_angle_rad[start:end], hub[start:end])}
    for g in range(capture.gauges):
        out[f"strain_{g}"] = _nrmse(capture.strain_counts[start:end, g].astype(float), strain[start:end, g])
    return out


def _validate(capture: Capture, hub: np.ndarray, strain: np.ndarray) -> tuple[dict[str, float], bool, str]:
    """NRMSE on the held-out part and the verdict (``VALIDATION_NRMSE_LIMIT``)."""
    start = capture.plan.validation_start
    if capture.samples < start + round(5.0 / capture.plan.period_s):
        tripped_s = capture.samples * capture.plan.period_s
        return {}, False, (f"the envelope stopped the experiment at {tripped_s:.2f} s, before the held-out part "
                           f"({start * capture.plan.period_s:.2f} s on) had 5 s of data")
    nrmse = _channel_nrmse(capture, hub, strain, start, capture.samples)
    for name, value in nrmse.items():
        limit = VALIDATION_NRMSE_LIMIT["hub" if name == "hub" else "strain"]
        if not value <= limit:
            return nrmse, False, f"validation NRMSE of {name} is {value:.3f}, above {limit:g} on the held-out part"
    return nrmse, True, "validated on the held-out part"


def _frequencies(guess: BeamParams, layout: _Layout, p: np.ndarray, gauge_xi: tuple[float, ...]) -> np.ndarray:
    """f1..fn [Hz] of the beam of the internal vector ``p``."""
    return build_model(_beam_of(guess, _natural(layout, p)), gauge_xi=gauge_xi).natural_frequencies_hz


def _frequency_sigma(guess: BeamParams, layout: _Layout, p: np.ndarray, covariance: np.ndarray,
                     gauge_xi: tuple[float, ...]) -> np.ndarray:
    """Standard deviations of f1..fn [Hz] by the delta method (finite-difference gradient) on ``covariance`` (of the
    internal vector ``p``)."""
    base = _frequencies(guess, layout, p, gauge_xi)
    gradient = np.empty((len(base), len(p)))
    for i in range(len(p)):
        h = 1e-6 if layout.log[i] else max(1e-6 * abs(p[i]), 1e-7)
        shifted = p.copy()
        shifted[i] += h
        gradient[:, i] = (_frequencies(guess, layout, shifted, gauge_xi) - base) / h
    return np.sqrt(np.clip(np.einsum("fi,ij,fj->f", gradient, covariance, gradient), 0.0, None))
