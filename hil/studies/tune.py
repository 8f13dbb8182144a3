"""The automatic tuner: cost weights per beam length from the fixed-point law's sampled loop.

The learned law's fixed point (``hil.studies.fixed_point``) depends on the cost only through
``Kp = Q C2B / R``, ``Kd = kappa S C1B / R``, ``Kw = W C3B / R`` and the tip blend alpha. With
R = C1B = C2B = 1 and C3B = sign(Kw) the tuner searches (Kp, Kd, Kw, alpha) for the shortest
2 % settling of a 0.5 rad step of the linear law (torque saturated; the unsaturated demand must
stay inside the limit), subject to the margins below on the nominal plant and on every
variant (EI +-20 %, tip mass +-50 %, and their four corners), with the nominal controller
configuration (the tip gains a drive would be commissioned with):

- every closed-loop |z| <= ``MAX_RADIUS`` below the Nyquist frequency;
- the dominant pole's damping ratio >= ``MIN_DAMPING``;
- the linear step inside +-0.5 % of the step (so the verdict's dwell peak-to-peak of 1 % holds) by
  half the step length.

Search: a coarse grid, then Nelder-Mead on a penalised settling time from the best grid points.
Where no law meets every margin the best penalised one is kept and ``meets_margins`` says so.
Then the learning rate: closed-loop learning runs (realistic sensors, learning from random
weights) over ``LEARNING_RATE_GRID``, all rates in one batched float run (``hil.studies.batched``,
bit-identical to the one-run float loop); best = converged first, then the smallest RMS tip error
over the last reference period (the rule ``sweep_learning_rate`` applies, shared with ``flexlink
paper --tune``); the chosen rate is then confirmed by one run of the fixed-point controller (its
verdict in ``fixed_confirmed``).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from firmware_model.config import ControllerConfig
from flexsim.params import BeamParams
from hil.core.configure import controller_config_for
from hil.core.full_state import full_state_settings, reduced_model, weights_for_gain
from hil.core.law_controller import FullStateLawController
from hil.core.lqr import best_lqr_weight
from hil.core.plant import Plant, PlantConfig
from hil.core.reference import default_reference, parse_reference
from hil.core.settings import SimResult, SimSettings, verdict_basis
from hil.core.settings_file import FRICTION_TABLE, ControllerSettings, friction_compensation_of
from hil.core.tuning_table import GAUGE_POSITIONS
from hil.studies.batched import BatchedLoop, member_of
from hil.studies.fixed_point import (
    LoopAnalysis,
    analyse_loop,
    fixed_point_law,
    fixed_point_step,
    sampled_loop,
    settling_time,
)

MAX_RADIUS = 0.995
"""Largest allowed |z| of a closed-loop pole below Nyquist."""
MIN_DAMPING = 0.5
"""Smallest allowed damping ratio of the dominant closed-loop pole."""
STEP_RAD = 0.5
"""Step of the settling / torque-limit check [rad]."""
REALISTIC_DAMPING = 0.005
"""Structural damping ratio of every flexible mode on the realistic plant (aluminium beam)."""
ANALYSIS_MODES = 4
"""Flexible modes of the plant the tuner (and the goal runs) use."""
EI_FACTORS = (0.8, 1.2)
TIP_MASS_FACTORS = (0.5, 1.5)
OBSERVER_HZ = 20.0
"""Bandwidth of the hub-velocity tracking observer [Hz] the tuned settings use."""
UNSETTLED_PENALTY_S = 100.0
FINE_BAND = 0.005
"""Half of the verdict's dwell peak-to-peak limit (1 % of the step): inside +-0.5 % the dwell cannot fail it."""
FINE_FRACTION = 0.5
"""The linear law must be inside ``FINE_BAND`` by this fraction of the step length (room for the learned law)."""
GRID = ((0.03, 0.06, 0.12, 0.25, 0.5, 1.0, 2.0), (0.03, 0.1, 0.3, 1.0), (-0.1, 0.0, 0.1), (0.05, 0.5, 0.95))
"""The coarse grid over (Kp [N*m/rad], Kd [N*m*s/rad], Kw [N*m], alpha) that seeds the local search."""
SIMPLEX_STEPS = (0.4, 0.4, 0.05, 1.0)
"""Nelder-Mead's first steps in (log Kp, log Kd, Kw, logit alpha): the settling time moves in whole periods."""


LENGTH_RANGE_M = (0.2, 2.0)
"""The beam lengths [m] the tuner supports (inclusive): the span of its goal lengths, the shipped table's; outside
it the goal reference, the margins and the learning-rate grid have not been shown to fit."""


def check_tunable(length_m: float) -> None:
    """``ValueError`` unless ``length_m`` [m] is inside ``LENGTH_RANGE_M``."""
    low, high = LENGTH_RANGE_M
    if not low <= length_m <= high:
        raise ValueError(f"length_m = {length_m:g} m is outside the tuner's range; allowed {low:g} <= length_m <= "
                         f"{high:g} m")


def goal_beam(length_m: float, modal_damping: float = REALISTIC_DAMPING) -> BeamParams:
    """The realistic beam of the goal: ``ANALYSIS_MODES`` modes, damping ``modal_damping`` on each."""
    return BeamParams(length_m=length_m, n_modes=ANALYSIS_MODES, modal_damping=modal_damping)


def tuning_beam(beam: BeamParams) -> BeamParams:
    """The beam the tuner designs on for ``beam``: ``ANALYSIS_MODES`` flexible modes, and ``REALISTIC_DAMPING`` on
    each unless ``beam`` states a damping (a per-mode tuple keeps its own modes);
    ``tuning_beam(BeamParams(length_m=L)) == goal_beam(L)``."""
    if isinstance(beam.modal_damping, tuple):
        return beam
    damping = beam.modal_damping if beam.modal_damping > 0.0 else REALISTIC_DAMPING
    return dataclasses.replace(beam, n_modes=ANALYSIS_MODES, modal_damping=damping)


def goal_plant_config(length_m: float, gauges: int, beam: BeamParams | None = None, **overrides: Any) -> PlantConfig:
    """``PlantConfig`` of the goal plant (``beam``, default ``goal_beam(length_m)``) with ``gauges`` gauges
    (``GAUGE_POSITIONS``); ``overrides`` set other fields."""
    if gauges not in GAUGE_POSITIONS:
        raise ValueError(f"gauges = {gauges!r} is not allowed; choose one of {', '.join(map(str, GAUGE_POSITIONS))}")
    return PlantConfig(beam=beam or goal_beam(length_m), gauge_xi=GAUGE_POSITIONS[gauges], **overrides)


def variant_beams(beam: BeamParams) -> list[BeamParams]:
    """``beam`` with EI x 0.8 / 1.2, tip mass x 0.5 / 1.5, and the four corners."""
    e, m = beam.youngs_modulus_pa, beam.tip_mass_kg
    singles = [(f, 1.0) for f in EI_FACTORS] + [(1.0, f) for f in TIP_MASS_FACTORS]
    corners = list(itertools.product(EI_FACTORS, TIP_MASS_FACTORS))
    return [dataclasses.replace(beam, youngs_modulus_pa=e * fe, tip_mass_kg=m * fm) for fe, fm in singles + corners]


def law_settings(kp: float, kd: float, kw: float, alpha: float) -> dict[str, Any]:
    """``ControllerConfig`` settings whose fixed-point law has these gains (R = C1B = C2B = 1, C3B = sign Kw)."""
    return {
        "cost": "extended", "q": kp, "r": 1.0, "s": kd, "strain_rate_weight": abs(kw), "c3b": 1.0 if kw >= 0 else -1.0,
        "c1b": 1.0, "c2b": 1.0, "tip_blend": alpha, "velocity_weight": "s",
        "velocity_estimator": "observer", "velocity_observer_hz": OBSERVER_HZ,
    }


@dataclass(frozen=True)
class Candidate:
    """One law's score: gains, nominal step (settling [s], overshoot [%], peak unsaturated demand [N*m]),
    worst |z| and dominant damping over the plant variants, the nominal analysis, the torque limit [N*m].
    ``law``: the cost settings when they are not ``law_settings(kp, kd, kw, alpha)`` (the full-state cost: kp, kd
    are then its gains on the rigid angle and rate, kw = 0, alpha = 1)."""

    kp: float
    kd: float
    kw: float
    alpha: float
    settling_time_s: float | None
    overshoot_pct: float
    peak_demand_nm: float
    worst_radius: float
    worst_damping: float
    nominal: LoopAnalysis
    torque_limit_nm: float
    fine_settling_time_s: float | None = None
    fine_limit_s: float = math.inf
    law: dict[str, Any] | None = None

    @property
    def meets_margins(self) -> bool:
        """Every margin holds (radius, damping, torque limit) and the nominal step settles."""
        return (self.worst_radius <= MAX_RADIUS and self.worst_damping >= MIN_DAMPING
                and self.settling_time_s is not None and self.peak_demand_nm <= self.torque_limit_nm
                and self.fine_settling_time_s is not None and self.fine_settling_time_s <= self.fine_limit_s)


class LawEvaluator:
    """Scores laws on one length: the nominal plant, its variants, the nominal controller configuration."""

    def __init__(self, plant_config: PlantConfig, base_settings: dict[str, Any] | None = None) -> None:
        self.plant_config = plant_config
        self.nominal = Plant(plant_config)
        self.variants = [Plant(dataclasses.replace(plant_config, beam=b)) for b in variant_beams(plant_config.beam)]
        self.base_settings = dict(base_settings or {})
        self.step_s = step_period_s(plant_config.beam.length_m) / 2.0
        self.duration_s = 1.5 * self.step_s

    def config(self, kp: float, kd: float, kw: float, alpha: float) -> ControllerConfig:
        """The nominal controller configuration for these gains."""
        return controller_config_for(self.nominal, **(self.base_settings | law_settings(kp, kd, kw, alpha)))

    def evaluate(self, kp: float, kd: float, kw: float, alpha: float, with_step: bool = True) -> Candidate:
        """Margins on every plant and (``with_step``) the nominal saturated step response."""
        return self.score(self.config(kp, kd, kw, alpha), (kp, kd, kw, alpha), None, with_step)

    def evaluate_full_state(self, flexible_modes: int, tip_weight: float, torque_noise_nm: float,
                            rate_weight: float = 0.0, robust_gain: tuple[float, ...] | None = None,
                            robust_observer_gain: tuple[tuple[float, ...], ...] | None = None,
                            refinement: dict[str, Any] | None = None) -> Candidate:
        """The full-state cost built from the observer-based LQR (``hil.core.full_state``), scored like a PD law;
        ``robust_gain`` / ``robust_observer_gain``: that design's state-feedback gain K / observer gain L refined
        for the plant variants (``refine_full_state``) instead; ``refinement``: the record of that refinement's check
        (``check_refined``), kept in the design result."""
        law = full_state_settings(self.nominal, flexible_modes, tip_weight, torque_noise_nm, rate_weight,
                                  None if robust_gain is None else np.array(robust_gain),
                                  None if robust_observer_gain is None else np.array(robust_observer_gain))
        config = controller_config_for(self.nominal, **(self.base_settings | FULL_STATE_ESTIMATOR | law))
        gain = fixed_point_law(config).state_gain
        design = {"full_state_modes": flexible_modes, "lqr_tip_weight": tip_weight, "torque_noise_nm": torque_noise_nm,
                  "lqr_rate_weight": rate_weight,
                  "robust_gain": None if robust_gain is None else tuple(float(v) for v in robust_gain),
                  "robust_observer_gain": None if robust_observer_gain is None else law["state_observer_l"],
                  "refinement": refinement}
        return self.score(config, (gain[0], gain[len(gain) // 2], 0.0, 1.0), FULL_STATE_ESTIMATOR | law | design)

    def score(self, config: ControllerConfig, gains: tuple[float, float, float, float], law: dict[str, Any] | None,
              with_step: bool = True) -> Candidate:
        """Margins of ``config``'s fixed point on every plant and (``with_step``) the nominal saturated step."""
        kp, kd, kw, alpha = gains
        nominal = analyse_loop(self.nominal, config)
        analyses = [nominal] + [analyse_loop(p, config) for p in self.variants]
        radius = max(a.radius for a in analyses)
        damping = min(a.dominant_damping for a in analyses)
        step = fixed_point_step(self.nominal, config, STEP_RAD, self.duration_s) if with_step and radius < 1.0 else None
        return Candidate(
            kp, kd, kw, alpha,
            settling_time_s=None if step is None else step.settling_time_s,
            fine_settling_time_s=None if step is None else settling_time(step.time_s, step.tip_rad, STEP_RAD, FINE_BAND),
            fine_limit_s=FINE_FRACTION * self.step_s,
            overshoot_pct=math.inf if step is None else step.overshoot_pct,
            peak_demand_nm=math.inf if step is None else step.peak_demand_nm,
            worst_radius=radius, worst_damping=damping, nominal=nominal,
            torque_limit_nm=config.torque_limit_nm, law=law,
        )


def penalised_settling(c: Candidate) -> float:
    """Objective: settling time [s] plus penalties for each violated margin (0 penalty when all hold)."""
    settling = UNSETTLED_PENALTY_S if c.settling_time_s is None else c.settling_time_s
    penalty = 1e3 * max(0.0, c.worst_radius - MAX_RADIUS) + 20.0 * max(0.0, MIN_DAMPING - c.worst_damping)
    if math.isfinite(c.peak_demand_nm):
        penalty += 10.0 * max(0.0, c.peak_demand_nm - c.torque_limit_nm)
    fine = UNSETTLED_PENALTY_S if c.fine_settling_time_s is None else c.fine_settling_time_s
    penalty += 10.0 * max(0.0, fine - c.fine_limit_s)
    return settling + penalty


def _unpack(v: np.ndarray) -> tuple[float, float, float, float]:
    """Search vector (log kp, log kd, kw, alpha-logit) -> gains."""
    return float(np.exp(v[0])), float(np.exp(v[1])), float(v[2]), float(1.0 / (1.0 + np.exp(-v[3])))


def tune_law(plant_config: PlantConfig, base_settings: dict[str, Any] | None = None, iterations: int = 200) -> Candidate:
    """The best law for ``plant_config``: grid, then Nelder-Mead from the three best grid points."""
    evaluator = LawEvaluator(plant_config, base_settings)
    grid = []
    for kp, kd, kw, alpha in itertools.product(*GRID):
        grid.append((penalised_settling(evaluator.evaluate(kp, kd, kw, alpha)), (kp, kd, kw, alpha)))
    grid.sort(key=lambda g: g[0])
    best: Candidate | None = None
    for _, (kp, kd, kw, alpha) in grid[:3]:
        alpha = min(max(alpha, 1e-3), 1.0 - 1e-3)
        start = np.array([math.log(kp), math.log(kd), kw, math.log(alpha / (1.0 - alpha))])
        simplex = np.vstack([start] + [start + step for step in np.diag(SIMPLEX_STEPS)])
        found = minimize(lambda v: penalised_settling(evaluator.evaluate(*_unpack(v))), start, method="Nelder-Mead",
                         options={"maxfev": iterations, "xatol": 1e-3, "fatol": 1e-3, "initial_simplex": simplex})
        candidate = evaluator.evaluate(*_unpack(found.x))
        if best is None or penalised_settling(candidate) < penalised_settling(best):
            best = candidate
    assert best is not None
    return best


FULL_STATE_GRID = ((1, 2, 3), tuple(float(w) for w in np.geomspace(1.0, 1000.0, 13)), (1e-3,), (0.0, 0.03, 0.1, 0.3, 1.0))
"""The full-state cost's design grid: (flexible modes the observer keeps, LQR tip weight, observer torque noise [N*m],
LQR weight on each flexible mode's rate)."""
FULL_STATE_ESTIMATOR = {"velocity_estimator": "observer", "velocity_observer_hz": OBSERVER_HZ}
"""The hub-velocity estimator the full-state settings keep (for the envelope, the fallback law and friction)."""
FULL_STATE_DESIGN_KEYS = ("full_state_modes", "lqr_tip_weight", "torque_noise_nm", "lqr_rate_weight", "robust_gain",
                          "robust_observer_gain", "refinement")
"""The design figures a full-state candidate's ``law`` carries beside its ``ControllerConfig`` fields (``refinement``:
``check_refined``'s record when the tuner refined the gain, adopted or not; None when it did not try)."""
FULL_STATE_SIMULATED = 8
"""The full-state candidates (best linear score first) whose law the tuner runs on the realistic plant."""
FULL_STATE_OVERSHOOT_PCT = 5.0
"""Overshoot [%] beyond which a full-state law is penalised (half of the goal's 10 %: room for the learned law)."""
LAW_PERIODS = 3
"""Reference periods of each law run of the full-state search (the last three steps are scored)."""
ROBUST_REFINED = 2
"""The full-state laws (best law-run score first) whose gain the tuner refines for the plant variants when no law
run holds on every variant within ``FINE_FRACTION`` of a step (``refine_full_state``)."""
NOMINAL_LAW_FACTOR = 1.2
"""The goal's nominal settling bound: at most this x the design's own law run directly (``hil.studies.goal``)."""
NOMINAL_LQR_FACTOR = 2.0
"""The goal's nominal settling bound: at most this x the true-state LQR's."""
ROBUST_NOMINAL_MARGIN = 0.9
"""A refined gain's nominal step must be inside its bound with this margin: ``nominal_bound_s``."""
ROBUST_NOMINAL_BAND = 0.015
"""A refined gain's nominal step must be inside +-1.5 % (not only the goal's 2 %) by its bound, and by
``NOMINAL_LAW_FACTOR`` x its own entry into +-``ROBUST_OUTER_BAND``: a learned law a little off the fixed point then
settles inside both halves of the goal's bound (2 x LQR and 1.2 x its law's). An overshoot at the 2 % band edge
moved the 2 % settling of the round-10 1.4 m refined law from 1.5 to 1.95 s between seeds (its 1.5 % settling:
2.33 s)."""
ROBUST_OUTER_BAND = 0.025
"""The outer band of that check (``ROBUST_NOMINAL_BAND``)."""
ROBUST_EVALUATIONS_K = 300
"""Nelder-Mead's evaluations of a refinement's first stage, K alone (each: the linear step on the nominal plant and 4
variants)."""
ROBUST_EVALUATIONS = 600
"""Nelder-Mead's evaluations of a refinement's second stage, K and the observer gain L together, from the first's."""
ROBUST_SIMPLEX = 0.3
"""The refinement's first step in the log of each gain entry."""


def linear_full_state_score(c: Candidate) -> float:
    """The full-state search's first ranking [s]: the linear step's settling with the torque-limit and fine-band
    penalties of ``penalised_settling``, 0.1 s per % of overshoot beyond ``FULL_STATE_OVERSHOOT_PCT``, and 100 s
    when any plant variant is unstable (the radius and damping margins are left to the law runs: with the
    unmodelled modes at their open-loop damping no full-state design meets them)."""
    settling = UNSETTLED_PENALTY_S if c.settling_time_s is None else c.settling_time_s
    fine = UNSETTLED_PENALTY_S if c.fine_settling_time_s is None else c.fine_settling_time_s
    penalty = 10.0 * max(0.0, fine - c.fine_limit_s) + 0.1 * max(0.0, c.overshoot_pct - FULL_STATE_OVERSHOOT_PCT)
    if math.isfinite(c.peak_demand_nm):
        penalty += 10.0 * max(0.0, c.peak_demand_nm - c.torque_limit_nm)
    return settling + penalty + (UNSETTLED_PENALTY_S if c.worst_radius >= 1.0 else 0.0)


def _worst_settling_s(run: SimResult) -> float:
    """The worst settling [s] of a run's last three complete steps (``UNSETTLED_PENALTY_S`` if one never settled)."""
    settling = [s.settling_time_s for s in run.metrics.steps if s.complete][-3:]
    return UNSETTLED_PENALTY_S if not settling or None in settling else max(settling)


def law_run_score(runs: list[SimResult], variant_limit_s: float = math.inf) -> float:
    """The full-state search's final ranking [s] of a law's runs (nominal first, then the goal's plant variants):
    the nominal worst settling of the last three steps (100 s if one never settled), 0.1 s per % of overshoot
    beyond ``FULL_STATE_OVERSHOOT_PCT``, 100 s per run whose verdict is not converged, and the worst variant's
    settling beyond ``variant_limit_s`` (a variant that settles late is one disturbance from not converging:
    the goal's robustness by construction)."""
    steps = [s for s in runs[0].metrics.steps if s.complete][-3:]
    overshoot = max((s.overshoot_pct for s in steps), default=math.inf)
    failed = sum(r.metrics.converged is not True for r in runs)
    late = max((_worst_settling_s(r) for r in runs[1:]), default=0.0) - variant_limit_s
    return (_worst_settling_s(runs[0]) + 0.1 * max(0.0, overshoot - FULL_STATE_OVERSHOOT_PCT) + UNSETTLED_PENALTY_S * failed
            + max(0.0, late))


def holds_every_variant(runs: list[SimResult], variant_limit_s: float) -> bool:
    """Every run of a law (nominal first, then the plant variants) converged and every variant's worst settling of
    the last three steps is within ``variant_limit_s``."""
    return (all(r.metrics.converged is True for r in runs)
            and max((_worst_settling_s(r) for r in runs[1:]), default=0.0) <= variant_limit_s)


def _linear_step_figures(plant: Plant, config: ControllerConfig, duration_s: float,
                         bands: tuple[float, ...] = (0.02, FINE_BAND)) -> tuple[tuple[float, ...], float]:
    """(settling [s] into each of ``bands`` (fractions of the step), overshoot [%]) of ``config``'s saturated linear
    step on ``plant``; ``UNSETTLED_PENALTY_S`` for a settling that does not happen within ``duration_s`` or an
    unstable loop (overshoot then inf)."""
    loop = sampled_loop(plant, config)
    if np.max(np.abs(np.linalg.eigvals(loop.a + np.outer(loop.b_tau, loop.k)))) >= 1.0:
        return tuple(UNSETTLED_PENALTY_S for _ in bands), math.inf
    step = fixed_point_step(plant, config, STEP_RAD, duration_s)
    settled = (settling_time(step.time_s, step.tip_rad, STEP_RAD, band) for band in bands)
    return tuple(UNSETTLED_PENALTY_S if s is None else s for s in settled), step.overshoot_pct


NOMINAL_BANDS = (0.02, ROBUST_NOMINAL_BAND, ROBUST_OUTER_BAND)
"""The nominal step's bands the refinement and its check look at (the goal's, the inner and the outer margin band)."""


def nominal_bound_s(lqr_settling_s: float) -> float:
    """The nominal settling bound [s] a refined gain must keep: ``ROBUST_NOMINAL_MARGIN`` x ``NOMINAL_LQR_FACTOR`` x
    the true-state LQR's ``lqr_settling_s`` [s]. The goal's other half, 1.2 x the shipped law's own settling, is kept by
    ``_nominal_excess_s``' second term. The observer-based LQR before refinement sets no bound: at 1.4 m its 1.2 x
    (1.49 s) leaves no refined gain found that holds tip mass x 0.5 (docs/beyond-paper.md); its settling is kept in
    the refinement record (``observer_lqr_settling_s``)."""
    return ROBUST_NOMINAL_MARGIN * NOMINAL_LQR_FACTOR * lqr_settling_s


def _nominal_excess_s(settling: tuple[float, ...], bound_s: float) -> float:
    """How far [s] a nominal step (settling into ``NOMINAL_BANDS``) is outside the refinement's nominal constraint:
    inside +-``ROBUST_NOMINAL_BAND`` by ``bound_s`` and by ``NOMINAL_LAW_FACTOR`` x its entry into the outer band."""
    _, inner, outer = settling
    return max(0.0, inner - bound_s) + max(0.0, inner - NOMINAL_LAW_FACTOR * outer)


def _refinement_plants(evaluator: LawEvaluator) -> list[Plant]:
    """The nominal plant, then EI x 0.8 / 1.2 and tip mass x 0.5 / 1.5 (the goal's robustness runs)."""
    return [evaluator.nominal] + evaluator.variants[:len(EI_FACTORS) + len(TIP_MASS_FACTORS)]


VARIANT_NAMES = ("EI x0.8", "EI x1.2", "tip mass x0.5", "tip mass x1.5")
"""The goal's plant variants, in ``_refinement_plants`` order after the nominal plant."""


def refine_full_state(evaluator: LawEvaluator, candidate: Candidate, nominal_bound: float) -> Candidate:
    """``candidate``'s design with its state-feedback gain K and its observer gain L refined for the goal's plant
    variants (a multi-model design): Nelder-Mead (``_restarted_nelder_mead``) over the log of each entry of K from
    the design's (``ROBUST_EVALUATIONS_K``), then of K and L together from there (``ROBUST_EVALUATIONS``),
    minimising the worst ``FINE_BAND`` settling of the saturated linear step over EI x 0.8 / 1.2 and tip mass x 0.5
    / 1.5 (the verdict's dwell peak-to-peak of 1 % needs the fine band), plus 10 x the nominal step's excess over
    its constraint (``_nominal_excess_s``: inside +-1.5 % by ``nominal_bound`` [s] and by 1.2 x its entry into
    +-2.5 %) and 0.2 s per % of nominal overshoot beyond ``FULL_STATE_OVERSHOOT_PCT``. L matters as much as K:
    the Kalman gain of the nominal model leaves the estimate of a lighter tip ringing (docs/beyond-paper.md,
    round 5). The weights are then solved from the refined
    K as from the LQR's (``hil.core.full_state.weights_for_gain``, which L does not enter): the fixed point is the
    refined K. Whether the result is adopted is ``check_refined``'s call."""
    law = candidate.law
    assert law is not None
    config = controller_config_for(evaluator.nominal, **(evaluator.base_settings | _shippable(law)))
    model = reduced_model(evaluator.nominal, law["full_state_modes"])
    start = np.asarray(fixed_point_law(config).state_gain)
    filter_start = np.array(config.state_observer_l, dtype=float)
    plants = _refinement_plants(evaluator)

    def gains(log_scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        filter_scale = np.exp(log_scale[start.size:]).reshape(filter_start.shape)
        return start * np.exp(log_scale[:start.size]), filter_start * filter_scale

    def objective(log_scale: np.ndarray) -> float:
        gain, filter_gain = gains(log_scale)
        trial = dataclasses.replace(config, state_weights=tuple(float(w) for w in weights_for_gain(model, gain)),
                                    state_observer_l=tuple(tuple(float(v) for v in row) for row in filter_gain))
        nominal, overshoot = _linear_step_figures(plants[0], trial, evaluator.step_s, NOMINAL_BANDS)
        fine = max(_linear_step_figures(p, trial, evaluator.step_s, (FINE_BAND,))[0][0] for p in plants[1:])
        return (fine + 10.0 * _nominal_excess_s(nominal, nominal_bound)
                + 0.2 * max(0.0, overshoot - FULL_STATE_OVERSHOOT_PCT))

    unchanged_filter = np.zeros(filter_start.size)
    first = _restarted_nelder_mead(lambda v: objective(np.concatenate((v, unchanged_filter))), np.zeros(start.size),
                                   ROBUST_EVALUATIONS_K)
    best = _restarted_nelder_mead(objective, np.concatenate((first, unchanged_filter)), ROBUST_EVALUATIONS)
    gain, filter_gain = gains(best)
    design = [law[k] for k in FULL_STATE_DESIGN_KEYS[:4]]
    return evaluator.evaluate_full_state(*design, robust_gain=tuple(float(v) for v in gain),
                                         robust_observer_gain=tuple(tuple(float(v) for v in row) for row in filter_gain))


def _restarted_nelder_mead(objective: Callable[[np.ndarray], float], start: np.ndarray, evaluations: int) -> np.ndarray:
    """The best point of Nelder-Mead from ``start`` (first steps ``ROBUST_SIMPLEX``), restarted from its best point
    until ``evaluations`` are spent: on a stepwise objective (settling in whole periods) a simplex can collapse on a
    plateau long before its budget (60-150 of 300 evaluations in the 1.4 m refinement)."""
    best, spent = start, 0
    while spent < evaluations:
        found = minimize(objective, best, method="Nelder-Mead",
                         options={"maxfev": evaluations - spent,
                                  "initial_simplex": np.vstack([best, best + ROBUST_SIMPLEX * np.eye(best.size)])})
        spent += max(int(found.nfev), 1)
        best = found.x
    return best


def variant_limit_s(evaluator: LawEvaluator, plant: Plant) -> float:
    """The latest [s] a variant's linear step may enter +-``FINE_BAND`` for the goal's verdict to see it settled: the
    step's length less the verdict's dwell on that plant (``hil.core.metrics``: inside 2 % and at most 1 % peak to
    peak over the dwell, which +-0.5 % guarantees)."""
    return evaluator.step_s - verdict_basis(plant).dwell_s


def check_refined(evaluator: LawEvaluator, refined: Candidate, nominal_bound: float) -> dict[str, Any]:
    """The linear check a refined gain must pass to be adopted: on every goal variant (``VARIANT_NAMES``) the
    saturated linear step stable and inside +-``FINE_BAND`` by ``variant_limit_s`` (so that the goal's verdict sees it
    settled), and the nominal step inside its constraint (``_nominal_excess_s`` = 0: inside +-1.5 % by
    ``nominal_bound`` [s] and by 1.2 x its entry into +-2.5 %). Returns the design result's ``refinement`` record:
    ``adopted``, the figures [s] and, when not adopted, ``reason`` (one line naming what failed)."""
    assert refined.law is not None
    config = controller_config_for(evaluator.nominal, **(evaluator.base_settings | _shippable(refined.law)))
    plants = _refinement_plants(evaluator)
    nominal, _ = _linear_step_figures(plants[0], config, evaluator.step_s, NOMINAL_BANDS)
    variants = {name: (_linear_step_figures(p, config, evaluator.step_s, (FINE_BAND,))[0][0],
                       variant_limit_s(evaluator, p)) for name, p in zip(VARIANT_NAMES, plants[1:])}
    failures = [f"{name} inside 0.5 % at {s:.2f} s > {limit:.2f} s" for name, (s, limit) in variants.items() if s > limit]
    if _nominal_excess_s(nominal, nominal_bound) > 0.0:
        failures.append(f"nominal inside 1.5 % at {nominal[1]:.2f} s, bound {nominal_bound:.2f} s and "
                        f"{NOMINAL_LAW_FACTOR:g} x {nominal[2]:.2f} s")
    record: dict[str, Any] = {
        "adopted": not failures, "nominal_bound_s": nominal_bound,
        "nominal_settling_s": nominal[0], "nominal_inner_settling_s": nominal[1], "nominal_outer_settling_s": nominal[2],
        "variant_fine_settling_s": {name: s for name, (s, _) in variants.items()},
        "variant_limit_s": {name: limit for name, (_, limit) in variants.items()}, "gain": refined.law["robust_gain"],
        "observer_gain": refined.law["robust_observer_gain"],
    }
    if failures:
        record["reason"] = "refined gain not adopted (linear check): " + "; ".join(failures)
    return record


def tune_full_state(plant_config: PlantConfig, base_settings: dict[str, Any] | None = None) -> Candidate:
    """The best full-state cost for ``plant_config``: every ``FULL_STATE_GRID`` design (modes up to the
    model's and below Nyquist) ranked by ``linear_full_state_score``; the ``FULL_STATE_SIMULATED`` best laws run
    directly (``law_run``: realistic sensors, ``LAW_PERIODS`` reference periods) on the plant and on EI x 0.8 / 1.2,
    tip mass x 0.5 / 1.5; least ``law_run_score`` wins (variants settled within ``FINE_FRACTION`` of a step).
    When none of them holds on every variant (``holds_every_variant``), the ``ROBUST_REFINED`` best have their gain
    refined for the variants (``refine_full_state``, nominal bound ``nominal_bound_s``); a refined gain that passes
    ``check_refined`` is run the same way and competes; one that fails it is dropped and the LQR design it came from
    keeps its gain, its ``refinement`` record saying why. Least score of all wins."""
    evaluator = LawEvaluator(plant_config, base_settings)
    nyquist_hz = 0.5 / evaluator.nominal.config.period_s
    below = sum(1 for f in evaluator.nominal.model.natural_frequencies_hz if f < nyquist_hz)
    modes = [m for m in FULL_STATE_GRID[0] if m <= max(1, below)]
    candidates = sorted((evaluator.evaluate_full_state(m, w, noise, rate)
                         for m, w, noise, rate in itertools.product(modes, *FULL_STATE_GRID[1:])), key=linear_full_state_score)
    beam, length_m = plant_config.beam, plant_config.beam.length_m
    gauges = len(plant_config.gauge_xi)
    duration_s = LAW_PERIODS * step_period_s(length_m)
    plants = [beam] + [dataclasses.replace(beam, youngs_modulus_pa=beam.youngs_modulus_pa * e, tip_mass_kg=beam.tip_mass_kg * m)
                       for e, m in [(f, 1.0) for f in EI_FACTORS] + [(1.0, f) for f in TIP_MASS_FACTORS]]
    limit_s = FINE_FRACTION * evaluator.step_s

    def runs(c: Candidate) -> list[SimResult]:
        return [law_run(length_m, gauges, _shippable(c.law), duration_s, b) for b in plants]

    scored = sorted(((law_run_score(r, limit_s), holds_every_variant(r, limit_s), c)
                     for c, r in ((c, runs(c)) for c in candidates[:FULL_STATE_SIMULATED])), key=lambda s: s[0])
    if not any(holds for _, holds, _ in scored):
        lqr_s = lqr_yardstick(length_m, beam)[0]
        for i, (score_s, holds, c) in enumerate(scored[:ROBUST_REFINED]):
            chosen = adopt_refined(evaluator, c, lqr_s)
            if chosen.law["refinement"]["adopted"]:
                refined_runs = runs(chosen)
                scored.append((law_run_score(refined_runs, limit_s), holds_every_variant(refined_runs, limit_s), chosen))
            else:
                scored[i] = (score_s, holds, chosen)
    return min(scored, key=lambda s: s[0])[2]


def adopt_refined(evaluator: LawEvaluator, candidate: Candidate, lqr_settling_s: float) -> Candidate:
    """``candidate``'s gain refined for the variants (``refine_full_state``, bound ``nominal_bound_s`` of
    ``lqr_settling_s`` [s], the true-state LQR's) if the refined gain passes ``check_refined``; else ``candidate``
    itself, the LQR's gain kept. Either way the design result's ``refinement`` says what the check found (and, when
    the LQR is kept, why)."""
    assert candidate.law is not None
    bound = nominal_bound_s(lqr_settling_s)
    refined = refine_full_state(evaluator, candidate, bound)
    record = check_refined(evaluator, refined, bound) | {"observer_lqr_settling_s": candidate.settling_time_s}
    kept = refined if record["adopted"] else candidate
    assert kept.law is not None
    return dataclasses.replace(kept, law=kept.law | {"refinement": record})


LEARNING_RATE_GRID = (0.05, 0.1, 0.2)
"""Learning rates the tuner's verification runs try."""
VERIFY_DURATION_S = 200.0
"""Length of each learning-rate verification run [s]."""
TWO_GAUGE_GAIN = 0.9
"""A second gauge is chosen only when it cuts the settling time below this fraction of one gauge's."""


def goal_reference(length_m: float) -> str:
    """The goal's reference spec for ``length_m`` (``hil.core.reference.default_reference``)."""
    return default_reference(length_m)


def step_period_s(length_m: float) -> float:
    """Square-wave period [s] of the goal reference (two steps)."""
    period = parse_reference(goal_reference(length_m)).period_s
    assert period is not None
    return period


def tail_rms_rad(sim: SimResult, tail_s: float) -> float:
    """RMS of reference - tip [rad] over the last ``tail_s`` seconds of a run (inf if not finite)."""
    time_s = sim.trajectory.array("time_s")
    tail = time_s >= time_s[-1] - tail_s
    error = sim.trajectory.array("reference_rad")[tail] - sim.trajectory.array("tip_rad")[tail]
    value = float(np.sqrt(np.mean(error**2)))
    return value if np.isfinite(value) else math.inf


def sweep_learning_rate(
    run_at: Callable[[float], SimResult], grid: tuple[float, ...], tail_s: float
) -> tuple[float, list[tuple[float, bool, float]]]:
    """Run ``run_at(rate)`` for each rate in ``grid``; best = converged first, then smallest tail RMS.

    Returns (best rate, rows of (rate, converged (None: too short), RMS tip error over the last ``tail_s`` s [rad])).
    """
    rows = []
    for rate in grid:
        result = run_at(rate)
        rows.append((rate, result.metrics.converged, tail_rms_rad(result, tail_s)))
    best = max(rows, key=lambda row: (row[1] is True, -row[2]))
    return best[0], rows


def learning_run(length_m: float, gauges: int, settings: dict[str, Any], duration_s: float, weight_seed: int = 0,
                 controller: str = "fixed", beam: BeamParams | None = None, **plant_overrides: Any) -> SimResult:
    """A goal run: realistic plant (``beam``, default ``goal_beam``) and sensors, learning from random weights;
    ``plant_overrides`` set other ``PlantConfig`` fields (e.g. a rig's ``torque_constant_scale``)."""
    from hil.studies.simulate import simulate  # imported here: simulate is the heavier module

    plant = goal_plant_config(length_m, gauges, beam, realistic_sensors=True, **plant_overrides)
    return simulate(SimSettings(plant=plant, controller=controller, controller_settings=settings | {"weight_seed": weight_seed},
                                reference=goal_reference(length_m), duration_s=duration_s))


def law_run(length_m: float, gauges: int, settings: dict[str, Any], duration_s: float,
            beam: BeamParams | None = None) -> SimResult:
    """The full-state cost's fixed-point law run directly (``hil.core.law_controller.FullStateLawController``) on the
    goal plant of ``beam`` (default ``goal_beam``) with realistic sensors, the goal reference."""
    from hil.studies.simulate import simulate  # imported here: simulate is the heavier module

    plant = goal_plant_config(length_m, gauges, beam, realistic_sensors=True)
    return simulate(SimSettings(plant=plant, controller="float", controller_settings=settings,
                                reference=goal_reference(length_m), duration_s=duration_s),
                    controller_of=lambda config: FullStateLawController(config, fixed_point_law(config).state_gain))


@dataclass(frozen=True)
class TuneResult:
    """The tuner's answer for one length.

    best: the chosen law (margins and linear step). per_gauges: the best law per gauge count tried.
    lqr_settling_s / lqr_tip_weight: the saturating LQR yardstick on the same plant.
    learning_rate, learning_rows: the verification sweep ((rate, converged, tail RMS [rad]); empty
    when not verified). settings: the ``ControllerConfig`` fields to ship. beam: the beam tuned on
    (``tuning_beam``; None: ``goal_beam(length_m)``).
    """

    length_m: float
    gauges: int
    best: Candidate
    per_gauges: dict[int, Candidate]
    lqr_settling_s: float
    lqr_tip_weight: float
    learning_rate: float
    learning_rows: list[tuple[float, bool, float]]
    settings: dict[str, Any]
    fixed_confirmed: bool | None = None
    beam: BeamParams | None = None

    @property
    def succeeded(self) -> bool:
        """Every margin met and, when verified, the fixed-point learning run converged."""
        return self.best.meets_margins and self.fixed_confirmed is not False

    def controller_settings(self) -> ControllerSettings:
        """The settings file of this result (``hil.core.settings_file``): the beam tuned on, its gauges, the goal
        plant's torque limit, the chosen ``ControllerConfig`` fields with the weight seed the verification runs
        learned from, the friction compensation of the beam's dry friction (if it has any), and ``margins``."""
        beam = self.beam or goal_beam(self.length_m)
        friction = friction_compensation_of(beam)
        controller = self.settings | {"weight_seed": 0} | ({} if friction is None else {FRICTION_TABLE: friction})
        return ControllerSettings(beam=beam, controller=controller,
                                  gauge_xi=GAUGE_POSITIONS[self.gauges], torque_limit_nm=PlantConfig.torque_limit_nm,
                                  margins=self.margins())

    def margins(self) -> dict[str, Any]:
        """The law's gains and margins and the LQR yardstick (finite values only; informational)."""
        b = self.best
        figures = {
            "kp_nm_per_rad": b.kp, "kd_nm_s_per_rad": b.kd, "kw_nm": b.kw, "tip_blend": b.alpha,
            "settling_time_s": b.settling_time_s, "fine_settling_time_s": b.fine_settling_time_s,
            "overshoot_pct": b.overshoot_pct, "peak_demand_nm": b.peak_demand_nm, "worst_radius": b.worst_radius,
            "max_radius": MAX_RADIUS, "worst_dominant_damping": b.worst_damping, "min_damping": MIN_DAMPING,
            "meets_margins": b.meets_margins, "fixed_confirmed": self.fixed_confirmed,
            "lqr_settling_s": self.lqr_settling_s,
        }
        return {k: v for k, v in figures.items()
                if isinstance(v, bool) or (isinstance(v, (int, float)) and math.isfinite(v))}

    def entry(self) -> dict[str, Any]:
        """The row for ``hil/core/tuned/tuned.json``."""
        b = self.best
        return {
            "length_m": self.length_m,
            "gauges": self.gauges,
            "controller_settings": self.settings,
            "analysis": {
                "kp_nm_per_rad": b.kp, "kd_nm_s_per_rad": b.kd, "kw_nm": b.kw, "tip_blend": b.alpha,
                "settling_time_s": b.settling_time_s, "fine_settling_time_s": b.fine_settling_time_s,
                "fine_limit_s": b.fine_limit_s, "overshoot_pct": b.overshoot_pct,
                "peak_demand_nm": b.peak_demand_nm, "worst_radius": b.worst_radius,
                "worst_dominant_damping": b.worst_damping, "meets_margins": b.meets_margins,
                "nominal": b.nominal.as_dict(),
                "lqr_settling_s": self.lqr_settling_s, "lqr_tip_weight": self.lqr_tip_weight,
                "learning_rows": [list(r) for r in self.learning_rows],
                "fixed_confirmed": self.fixed_confirmed,
                **({} if b.law is None else {"full_state_design": {k: b.law[k] for k in FULL_STATE_DESIGN_KEYS}}),
            },
        }


def lqr_yardstick(length_m: float, beam: BeamParams | None = None) -> tuple[float, float]:
    """(settling time [s], tip weight) of the best saturating LQR on the goal plant (``beam``) and a 0.5 rad step."""
    plant = Plant(goal_plant_config(length_m, 1, beam))
    ss = plant.model.ss
    best = best_lqr_weight(plant.integrator.phi, plant.integrator.gamma, ss.c[ss.output_index("tip_angle_rad")],
                           plant.config.torque_limit_nm, plant.config.period_s, STEP_RAD, step_period_s(length_m) / 2)
    return float(best.settling_time_s), best.tip_weight


TUNED_COSTS = ("extended", "full-state")
"""The costs ``tune_beam`` places: the extended cost's (Kp, Kd, Kw, alpha) or the full-state cost's design."""


def tune_length(length_m: float, gauges: int | None = None, verify: bool = True,
                learning_rates: tuple[float, ...] = LEARNING_RATE_GRID, cost: str = "extended") -> TuneResult:
    """Tune one length of the built-in beam (``tune_beam`` of ``BeamParams(length_m=length_m)``)."""
    return tune_beam(BeamParams(length_m=length_m), gauges, verify, learning_rates, cost)


def tune_beam(beam: BeamParams, gauges: int | None = None, verify: bool = True,
              learning_rates: tuple[float, ...] = LEARNING_RATE_GRID, cost: str = "extended") -> TuneResult:
    """Tune one beam (on ``tuning_beam(beam)``): the law per gauge count (1 and 2 unless ``gauges``), then the
    learning rate; ``ValueError`` for a length outside ``LENGTH_RANGE_M`` or a cost not in ``TUNED_COSTS``.
    The full-state cost's learning rates are verified with the one-run float loop (the batched loop has no
    observer)."""
    check_tunable(beam.length_m)
    if cost not in TUNED_COSTS:
        raise ValueError(f"cost = {cost!r} is not allowed; choose one of {', '.join(TUNED_COSTS)}")
    beam = tuning_beam(beam)
    length_m = beam.length_m
    counts = (gauges,) if gauges is not None else tuple(GAUGE_POSITIONS)
    search = tune_law if cost == "extended" else tune_full_state
    per_gauges = {n: search(goal_plant_config(length_m, n, beam)) for n in counts}
    chosen = min(per_gauges, key=lambda n: penalised_settling(per_gauges[n]) / (1.0 if n == min(counts) else TWO_GAUGE_GAIN))
    best = per_gauges[chosen]
    settings = law_settings(best.kp, best.kd, best.kw, best.alpha) if best.law is None else _shippable(best.law)
    rate, rows, confirmed = LEARNING_RATE_GRID[1], [], None
    if verify and best.law is not None:
        rate, rows = sweep_learning_rate(
            lambda lr: learning_run(length_m, chosen, settings | {"learning_rate": lr}, VERIFY_DURATION_S, controller="float",
                                    beam=beam), learning_rates, step_period_s(length_m))
    elif verify:
        rate, rows = batched_rate_sweep(length_m, chosen, settings, learning_rates, VERIFY_DURATION_S, beam)
        fixed = learning_run(length_m, chosen, settings | {"learning_rate": rate}, VERIFY_DURATION_S, beam=beam)
        confirmed = bool(fixed.metrics.converged)
    lqr_settling, lqr_weight = lqr_yardstick(length_m, beam)
    return TuneResult(length_m, chosen, best, per_gauges, lqr_settling, lqr_weight, rate, rows,
                      settings | {"learning_rate": rate}, confirmed, beam)


def _shippable(law: dict[str, Any]) -> dict[str, Any]:
    """The ``ControllerConfig`` fields of a full-state design (its design figures dropped)."""
    return {k: v for k, v in law.items() if k not in FULL_STATE_DESIGN_KEYS}


def batched_rate_sweep(length_m: float, gauges: int, settings: dict[str, Any], rates: tuple[float, ...],
                       duration_s: float, beam: BeamParams | None = None) -> tuple[float, list[tuple[float, bool | None, float]]]:
    """The learning-rate verification in one batched float run (goal plant of ``beam``, realistic sensors, weight
    seed 0).

    Returns (best rate, rows of (rate, converged (None: too short), RMS tip error over the last
    reference period [rad], inf when not finite)); best as ``sweep_learning_rate`` picks it.
    """
    plant = goal_plant_config(length_m, gauges, beam, realistic_sensors=True)
    members = [member_of(SimSettings(plant=plant, controller="float", reference=goal_reference(length_m),
                                     controller_settings=settings | {"learning_rate": rate, "weight_seed": 0},
                                     duration_s=duration_s)) for rate in rates]
    loop = BatchedLoop(members, goal_reference(length_m), record=True)
    verdicts = loop.run(duration_s)
    trajectory = loop.trajectory
    tail = trajectory.time_s >= trajectory.time_s[-1] - step_period_s(length_m)
    with np.errstate(over="ignore", invalid="ignore"):
        rms = np.sqrt(np.mean((trajectory.reference_rad[tail, None] - trajectory.tip_rad[tail]) ** 2, axis=0))
    rows = [(rate, metrics.converged, float(r) if np.isfinite(r) else math.inf)
            for rate, metrics, r in zip(rates, verdicts, rms)]
    best = max(rows, key=lambda row: (row[1] is True, -row[2]))
    return best[0], rows
