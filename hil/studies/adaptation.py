"""What online learning buys when the plant changes during a run: the learner against its own law and the LQRs.

Per length and scenario (``SCENARIOS``: payload x0.5 and x2 at mid-run, EI -20 % ramped over the whole run, hub
friction doubled, torque constant -30 %, gauge gain -15 %, each at mid-run but the ramp) the same plant change
(``flexsim.plant_change``) is run under every controller of ``CONTROLLERS``:

- ``ann_learning_random``: the float ANN with the shipped tuned settings, learning on, from random weights;
- ``ann_learning_tuned``: the same, learning on, from *tuned weights* (the weights that network holds after a
  pre-training run on the nominal plant, ``pretrain``);
- ``ann_frozen``: the same network frozen at the tuned weights (learning off);
- ``law``: the learning rule's fixed-point law run directly (``hil.core.law_controller``,
  ``hil.studies.fixed_point.fixed_point_law``);
- ``lqr``: the saturating LQR on the true state (``hil.core.lqr``);
- ``observer_lqr``: the same gain on a Kalman estimate from the encoder and the gauges (``hil.core.observer_lqr``).

The plant: the goal plant of ``hil.studies.tune`` (4 modes, zeta = 0.5 %, the tuned gauges, realistic sensor noise
and offset, 14-bit encoder), the goal reference (10-s steps, 20-s beyond 1.4 m), ``steps`` steps with the change at
the middle step boundary. The friction scenario's nominal plant has hub Coulomb friction ``FRICTION_HOLD_RAD`` x Kp
(static 1.3 x that), so the tuned law's stuck offset is 0.5 % of the step before the doubling (the other
scenarios have none: a dry-friction plant runs 12 x slower).

Figures per run (``score``, on ``hil.core.metrics.run_metrics``'s steps): before the change, the last 3 steps
(all settled, worst 2 % settling, worst overshoot); after it, every step (all of the last 3 settled, worst
settling, worst overshoot); the time to re-converge (from the change to the settling instant of the first step
after which every step settled; None when the last step is not settled); the RMS tip error over the last
reference period; the peak |applied torque| after the change.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.float_controller import FloatController
from firmware_model.interface import Controller
from firmware_model.weights import Weights
from flexsim.plant_change import PlantChange
from hil.core.configure import controller_config_for
from hil.core.controllers import lqr_design_gain
from hil.core.lqr import LqrController
from hil.core.observer_lqr import observer_lqr_for
from hil.core.law_controller import FixedLawController, LawGains
from hil.core.metrics import RunMetrics, StepMetrics, run_metrics
from hil.core.plant import Plant, PlantConfig
from hil.core.reference import parse_reference
from hil.core.settings import verdict_basis
from hil.core.tuning_table import tuned_entry
from hil.studies.closed_loop import ClosedLoop
from hil.studies.fixed_point import fixed_point_law
from hil.studies.tune import goal_beam, goal_plant_config, goal_reference, step_period_s

CONTROLLERS = ("ann_learning_random", "ann_learning_tuned", "ann_frozen", "law", "lqr", "observer_lqr")
SCENARIOS = ("payload_x0.5", "payload_x2", "ei_-20pct_ramp", "friction_x2", "torque_constant_-30pct",
             "gauge_gain_-15pct")
FRICTION_HOLD_RAD = 0.0025
"""Nominal hub Coulomb friction of the friction scenario over the tuned law's Kp [rad]: Tc = Kp x 0.0025 rad."""
STATIC_OVER_COULOMB = 1.3
JUDGED_STEPS = 3
"""Steps judged before and after the change (the verdict's 3)."""


@dataclass(frozen=True)
class Case:
    """One run: ``length_m``, ``scenario``, ``controller``, ``steps`` (reference steps), ``weights_path`` (the tuned
    weights, for the controllers that start from them), ``seed`` (sensor noise and random weights)."""

    length_m: float
    scenario: str
    controller: str
    steps: int
    weights_path: str | None = None
    seed: int = 0

    @property
    def duration_s(self) -> float:
        """``steps`` steps of the goal reference [s]."""
        return self.steps * step_period_s(self.length_m) / 2.0

    @property
    def change_s(self) -> float:
        """The middle step boundary [s]: where the step changes happen and where before/after split."""
        return (self.steps // 2) * step_period_s(self.length_m) / 2.0


def settings_of(length_m: float) -> tuple[int, dict[str, Any]]:
    """(gauges, ControllerConfig fields) of the shipped tuned entry for ``length_m`` (``ValueError`` if none)."""
    entry = tuned_entry(length_m)
    if entry is None:
        raise ValueError(f"no tuned settings shipped for length_m = {length_m!r}; allowed the tuned lengths")
    return entry.gauges, dict(entry.controller_settings)


def nominal_plant(length_m: float, scenario: str | None = None, seed: int = 0) -> PlantConfig:
    """The plant before ``scenario``'s change (None: the nominal plant; module docstring)."""
    gauges, settings = settings_of(length_m)
    beam = goal_beam(length_m)
    if scenario == "friction_x2":
        coulomb = FRICTION_HOLD_RAD * settings["q"] * settings.get("c2b", 1.0) / settings.get("r", 1.0)
        beam = dataclasses.replace(beam, coulomb_friction_nm=coulomb, static_friction_nm=STATIC_OVER_COULOMB * coulomb,
                                   stribeck_velocity_rad_s=0.05)
    return goal_plant_config(length_m, gauges, beam, realistic_sensors=True, seed=seed)


def scenario_change(plant: PlantConfig, scenario: str, change_s: float, duration_s: float) -> PlantChange:
    """The ``PlantChange`` of ``scenario`` on ``plant`` (``ValueError`` for an unknown scenario)."""
    beam = plant.beam
    if scenario in ("payload_x0.5", "payload_x2"):
        return PlantChange.of(change_s, {"tip_mass_kg": beam.tip_mass_kg * (0.5 if scenario == "payload_x0.5" else 2.0)})
    if scenario == "ei_-20pct_ramp":
        return PlantChange.of(0.0, {"youngs_modulus_pa": 0.8 * beam.youngs_modulus_pa}, ramp_s=duration_s)
    if scenario == "friction_x2":
        return PlantChange.of(change_s, {"coulomb_friction_nm": 2.0 * beam.coulomb_friction_nm,
                                         "static_friction_nm": 2.0 * beam.static_friction_nm})
    if scenario == "torque_constant_-30pct":
        return PlantChange.of(change_s, {"torque_constant_scale": 0.7 * plant.torque_constant_scale})
    if scenario == "gauge_gain_-15pct":
        return PlantChange.of(change_s, {"gauge_gain_scale": 0.85 * plant.gauge_gain_scale})
    raise ValueError(f"scenario = {scenario!r} is not allowed; choose one of {', '.join(SCENARIOS)}")


def build(case: Case, plant: Plant) -> Controller:
    """The controller of ``case`` for ``plant`` (``ValueError`` for an unknown controller)."""
    _, settings = settings_of(case.length_m)
    if case.controller == "ann_learning_random":
        return FloatController(controller_config_for(plant, **settings, weight_seed=case.seed))
    if case.controller in ("ann_learning_tuned", "ann_frozen"):
        if case.weights_path is None:
            raise ValueError(f"Case.weights_path is None: {case.controller} starts from the tuned weights")
        learning = {"learning_enabled": case.controller == "ann_learning_tuned"}
        return FloatController(controller_config_for(plant, **settings, **learning), Weights.load(case.weights_path))
    config = controller_config_for(plant, **settings)
    if case.controller == "law":
        law = fixed_point_law(config)
        return FixedLawController(config, LawGains(law.kp, law.kd, law.kw, law.alpha))
    if case.controller == "lqr":
        return LqrController(config, lqr_gain_of(case.length_m), lambda: plant.state)
    if case.controller == "observer_lqr":
        return observer_lqr_for(config, plant, lqr_gain_of(case.length_m))
    raise ValueError(f"controller = {case.controller!r} is not allowed; choose one of {', '.join(CONTROLLERS)}")


@functools.lru_cache(maxsize=16)
def lqr_gain_of(length_m: float) -> np.ndarray:
    """The LQR gain of the nominal plant of ``length_m`` (``hil.core.controllers.lqr_design_gain``; dry friction is
    not in the linear model, so every scenario's nominal plant shares it), computed once per process."""
    plant = Plant(nominal_plant(length_m))
    _, settings = settings_of(length_m)
    return lqr_design_gain(controller_config_for(plant, **settings), plant)


def pretrain(length_m: float, duration_s: float, path: Path, seed: int = 0) -> Path:
    """Learn from random weights on the nominal plant for ``duration_s`` [s]; the weights saved to ``path``."""
    plant = Plant(nominal_plant(length_m, None, seed))
    controller = build(Case(length_m, "nominal", "ann_learning_random", 2, seed=seed), plant)
    ClosedLoop(plant, controller, parse_reference(goal_reference(length_m)), record_telemetry=False).run(duration_s)
    assert isinstance(controller, FloatController)
    controller.weights.save(path)
    return path


def run_case(case: Case) -> dict[str, Any]:
    """Run ``case`` and ``score`` it."""
    config = nominal_plant(case.length_m, case.scenario, case.seed)
    change = scenario_change(config, case.scenario, case.change_s, case.duration_s)
    plant = Plant(dataclasses.replace(config, plant_changes=(change,)))
    controller = build(case, plant)
    loop = ClosedLoop(plant, controller, parse_reference(goal_reference(case.length_m)), record_telemetry=False)
    t = loop.run(case.duration_s)
    time_s, tip, reference = t.array("time_s"), t.array("tip_rad"), t.array("reference_rad")
    torque = t.array("applied_torque_nm")
    metrics = run_metrics(time_s, tip, reference, torque, verdict_basis(plant))
    tail = time_s >= time_s[-1] + plant.config.period_s - step_period_s(case.length_m) - 1e-9
    return {"length_m": case.length_m, "scenario": case.scenario, "controller": case.controller,
            "change_s": case.change_s, "duration_s": case.duration_s,
            **score(metrics, case.change_s),
            "tail_rms_rad": float(np.sqrt(np.mean((tip[tail] - reference[tail]) ** 2))),
            "peak_torque_after_nm": float(np.max(np.abs(torque[time_s >= case.change_s - 1e-9]))),
            "changes_applied": len(plant.changes_applied)}


def _window(steps: list[StepMetrics]) -> dict[str, Any]:
    """All settled, worst settling and worst overshoot of ``steps`` (None where a figure is absent)."""
    settling = [s.settling_time_s for s in steps]
    overshoot = [s.overshoot_pct for s in steps if s.overshoot_pct is not None]
    return {"steps": len(steps), "settled": bool(steps) and all(s.settled for s in steps),
            "settling_s": None if not steps or any(v is None for v in settling) else max(settling),
            "overshoot_pct": max(overshoot) if overshoot else None}


def score(metrics: RunMetrics, change_s: float) -> dict[str, Any]:
    """The before/after figures of a run's complete steps around ``change_s`` (module docstring)."""
    steps = [s for s in metrics.steps if s.complete]
    before = [s for s in steps if s.end_s < change_s - 1e-9][-JUDGED_STEPS:]
    after = [s for s in steps if s.start_s >= change_s - 1e-9]
    judged = _window(after[-JUDGED_STEPS:])
    return {"verdict": metrics.verdict, "before": _window(before),
            "after": _window(after) | {"converged": judged["settled"]},
            "reconverge_s": reconverge_s(after, change_s)}


def reconverge_s(after: list[StepMetrics], change_s: float) -> float | None:
    """From ``change_s`` to the settling instant of the first step of the settled run of steps that ends the run."""
    first = len(after)
    while first > 0 and after[first - 1].settled:
        first -= 1
    if first == len(after):
        return None
    step = after[first]
    assert step.settling_time_s is not None
    return float(step.start_s + step.settling_time_s - change_s)


def verdict(learner: dict[str, Any], other: dict[str, Any], margin: float = 0.1) -> str:
    """``helps`` / ``hurts`` / ``neutral``: the learner's run against ``other``'s after the change.

    Re-converging where the other does not (or not re-converging where it does) decides; else the worst settling
    after the change, then the tail RMS, differing by more than ``margin`` (relative) decide; else neutral.
    """
    mine, theirs = learner["reconverge_s"], other["reconverge_s"]
    if (mine is None) != (theirs is None):
        return "helps" if theirs is None else "hurts"
    for key, value_of in (("settling", lambda r: r["after"]["settling_s"]), ("rms", lambda r: r["tail_rms_rad"])):
        a, b = value_of(learner), value_of(other)
        if a is None or b is None or not math.isfinite(a) or not math.isfinite(b):
            continue
        if a < (1.0 - margin) * b:
            return "helps"
        if a > (1.0 + margin) * b:
            return "hurts"
    return "neutral"
