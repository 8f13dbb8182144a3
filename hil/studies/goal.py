"""The issue-10 goal per length: the default controller with the shipped tuned settings, learning from random weights.

Per length (``GOAL_LENGTHS_M``), on the realistic plant (``hil.studies.tune.goal_beam``: 4 modes,
zeta = 0.5 % on each), fixed-point controller, 14-bit encoder, gauge-estimated tip with the
tuned number of gauges, realistic sensor noise, 10-s steps (20-s beyond 1.4 m):

- ``seeds`` weight seeds over ``duration_s``: converged (``RunMetrics.converged``, whole run) and
  converged over the last ``TAIL_S`` seconds; overshoot and settling time = the worst of the
  last three steps;
- the settling bound: 2 x the saturating LQR's, or, where the tuned fixed-point law itself
  cannot reach that (its linear settling > 2 x LQR), 1.2 x that law's settling time; for
  ``cost="full-state"`` both, 2 x the LQR and 1.2 x the observer-based LQR's, that law run directly on the
  same plant and sensors for the same time (``hil.studies.tune.law_run``, ``GoalRow.law_run``);
- robustness: seed 0 with EI x 0.8 / 1.2 and tip mass x 0.5 / 1.5 (the same tuned settings);
- float vs fixed: RMS tip difference of seed 0 as a fraction of the step;
- the paper's undamped idealisation (zeta = 0), seed 0.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.core.metrics import run_metrics
from hil.core.settings import SimResult, verdict_basis
from hil.core.tuning_table import TunedEntry, tuned_entry
from hil.studies.tune import (
    NOMINAL_LAW_FACTOR,
    NOMINAL_LQR_FACTOR,
    STEP_RAD,
    goal_beam,
    law_run,
    learning_run,
)

GOAL_LENGTHS_M = (0.2, 0.4, 0.8, 1.2, 1.4, 1.6, 2.0)
TAIL_S = 100.0
"""The "still converged" window at the end of a run [s]."""
LAST_STEPS = 3
MAX_OVERSHOOT_PCT = 10.0
LQR_FACTOR = NOMINAL_LQR_FACTOR
LAW_FACTOR = NOMINAL_LAW_FACTOR
MAX_FLOAT_FIXED_PCT = 1.0
PLOT_TAIL_PERIODS = 2
"""Reference periods of seed 0 kept for the goal figure."""
VARIANTS = {"EI x0.8": (0.8, 1.0), "EI x1.2": (1.2, 1.0), "tip mass x0.5": (1.0, 0.5), "tip mass x1.5": (1.0, 1.5)}


@dataclass(frozen=True)
class RunScore:
    """One run's figures: converged (the verdict of the whole run; "too short" counts as not), converged_tail
    (the verdict of its last ``TAIL_S``), overshoot_pct and settling_time_s (worst of the last three
    complete steps; None: one of them never entered the band for good)."""

    converged: bool
    converged_tail: bool
    overshoot_pct: float
    settling_time_s: float | None

    @property
    def holds(self) -> bool:
        """Converged over the run and over the tail."""
        return self.converged and self.converged_tail


def score(result: SimResult, tail_s: float = TAIL_S) -> RunScore:
    """``RunScore`` of a finished run."""
    t = result.trajectory
    time_s, tip, ref, torque = (t.array(k) for k in ("time_s", "tip_rad", "reference_rad", "applied_torque_nm"))
    n = min(len(time_s), round(tail_s / result.settings.plant.period_s))
    tail = run_metrics(time_s[-n:], tip[-n:], ref[-n:], torque[-n:], verdict_basis(result.plant))
    last = [s for s in result.metrics.steps if s.complete][-LAST_STEPS:]
    settling = [s.settling_time_s for s in last]
    return RunScore(
        converged=result.metrics.converged is True,
        converged_tail=tail.converged is True,
        overshoot_pct=max(s.overshoot_pct for s in last),
        settling_time_s=None if any(v is None for v in settling) else max(settling),
    )


@dataclass
class GoalRow:
    """The goal's figures for one length (see the module docstring)."""

    length_m: float
    gauges: int
    settings: dict[str, Any]
    law_settling_s: float | None
    lqr_settling_s: float
    seeds: list[RunScore] = field(default_factory=list)
    variants: dict[str, RunScore] = field(default_factory=dict)
    undamped: RunScore | None = None
    float_fixed_rms_pct: float | None = None
    tail: dict[str, list[float]] = field(default_factory=dict)
    cost: str = "extended"
    law_run: RunScore | None = None
    design: dict[str, Any] = field(default_factory=dict)
    """The full-state design the tuner chose (``hil.studies.tune.FULL_STATE_DESIGN_KEYS``; empty for the other costs)."""

    @property
    def settling_bound_s(self) -> float:
        """2 x LQR, or 1.2 x the tuned law's settling where that law cannot reach 2 x LQR; for the full-state
        cost both: 1.2 x its law's (the observer-based LQR's: its run's settling, else the linear analysis's) and
        2 x the true-state LQR's."""
        lqr_bound = LQR_FACTOR * self.lqr_settling_s
        if self.cost == "full-state":
            law = self.law_settling_s if self.law_run is None else self.law_run.settling_time_s
            return min(lqr_bound, LAW_FACTOR * law) if law is not None else lqr_bound
        if self.law_settling_s is None or self.law_settling_s <= lqr_bound:
            return lqr_bound
        return LAW_FACTOR * self.law_settling_s

    @property
    def bound_kind(self) -> str:
        """Which bound applies: "2x LQR" or "1.2x law"."""
        return "2x LQR" if self.settling_bound_s == LQR_FACTOR * self.lqr_settling_s else "1.2x law"

    @property
    def worst_settling_s(self) -> float | None:
        """The worst seed's settling time (None if any seed did not settle)."""
        values = [s.settling_time_s for s in self.seeds]
        return None if not values or any(v is None for v in values) else max(values)

    @property
    def worst_overshoot_pct(self) -> float:
        """The worst seed's overshoot [%]."""
        return max(s.overshoot_pct for s in self.seeds)

    @property
    def goal_met(self) -> bool:
        """Every seed holds, overshoot and settling within bounds, every variant holds, float ~ fixed."""
        settling = self.worst_settling_s
        return (
            bool(self.seeds) and all(s.holds for s in self.seeds)
            and self.worst_overshoot_pct <= MAX_OVERSHOOT_PCT
            and settling is not None and settling <= self.settling_bound_s
            and all(v.holds for v in self.variants.values())
            and (self.float_fixed_rms_pct is None or self.float_fixed_rms_pct <= MAX_FLOAT_FIXED_PCT)
        )

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict with the derived figures."""
        return dataclasses.asdict(self) | {
            "settling_bound_s": self.settling_bound_s, "bound_kind": self.bound_kind,
            "worst_settling_s": self.worst_settling_s, "worst_overshoot_pct": self.worst_overshoot_pct,
            "goal_met": self.goal_met,
        }


def trajectory_tail(result: SimResult, periods: int) -> dict[str, list[float]]:
    """The last ``periods`` reference periods of a run (time [s], reference, tip [rad], applied torque [N*m]), for plots."""
    reference = result.reference.period_s or result.settings.duration_s
    n = round(periods * reference / result.settings.plant.period_s)
    t = result.trajectory
    return {name: [float(v) for v in t.array(name)[-n:]]
            for name in ("time_s", "reference_rad", "tip_rad", "applied_torque_nm")}


def float_fixed_rms_pct(fixed: SimResult, float_run: SimResult) -> float:
    """RMS difference of the two runs' tip angles as a percentage of the step."""
    a, b = fixed.trajectory.array("tip_rad"), float_run.trajectory.array("tip_rad")
    return float(np.sqrt(np.mean((a - b) ** 2)) / STEP_RAD * 100.0)


def full_state_entry(length_m: float, verify: bool = True) -> TunedEntry:
    """The full-state cost tuned now for ``length_m`` (``tune_length(..., cost="full-state")``, one gauge; ``verify``:
    with the learning-rate sweep, else the tuner's default rate)."""
    from hil.studies.tune import tune_length

    entry = tune_length(length_m, gauges=1, verify=verify, cost="full-state").entry()
    return TunedEntry(entry["length_m"], entry["gauges"], entry["controller_settings"], analysis=entry["analysis"])


def goal_row(length_m: float, duration_s: float, seeds: int = 5, robustness: bool = True,
             entry: TunedEntry | None = None, cost: str = "extended", verify: bool = True) -> GoalRow:
    """Run the goal for one length with the shipped tuned entry (``ValueError`` when none is shipped), or with
    ``cost="full-state"`` the full-state cost tuned on the spot (``full_state_entry``)."""
    if entry is None:
        entry = full_state_entry(length_m, verify) if cost == "full-state" else tuned_entry(length_m)
    if entry is None:
        raise ValueError(f"no tuned settings shipped for length_m = {length_m!r}; run flexlink tune --ship")
    analysis = entry.analysis
    row = GoalRow(length_m, entry.gauges, entry.controller_settings, analysis.get("settling_time_s"),
                  float(analysis["lqr_settling_s"]), cost=cost, design=dict(analysis.get("full_state_design", {})))

    def run(seed: int = 0, controller: str = "fixed", beam=None) -> SimResult:
        return learning_run(length_m, entry.gauges, entry.controller_settings, duration_s, seed, controller, beam)

    first = run(0)
    row.tail = trajectory_tail(first, PLOT_TAIL_PERIODS)
    if cost == "full-state":
        row.law_run = score(law_run(length_m, entry.gauges, entry.controller_settings, duration_s))
    row.seeds = [score(first)] + [score(run(seed)) for seed in range(1, seeds)]
    if robustness:
        nominal = goal_beam(length_m)
        for name, (ei, mass) in VARIANTS.items():
            beam = dataclasses.replace(nominal, youngs_modulus_pa=nominal.youngs_modulus_pa * ei,
                                       tip_mass_kg=nominal.tip_mass_kg * mass)
            row.variants[name] = score(run(beam=beam))
        row.undamped = score(run(beam=goal_beam(length_m, 0.0)))
        row.float_fixed_rms_pct = float_fixed_rms_pct(first, run(0, "float"))
    return row


def plot_goal(rows: list[GoalRow], path: Path) -> Path:
    """Two figures' worth in one file: the settling times per length (learned worst seed, linear law, LQR,
    bound) and each length's last two reference periods of seed 0 (tip and reference)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 3 + 2 * ((len(rows) + 1) // 2)))
    grid = fig.add_gridspec(1 + (len(rows) + 1) // 2, 2)
    bars = fig.add_subplot(grid[0, :])
    x = np.arange(len(rows))
    learned = [r.worst_settling_s or np.nan for r in rows]
    bars.bar(x - 0.3, learned, 0.2, label="learned (worst seed, last 3 steps)")
    bars.bar(x - 0.1, [r.law_settling_s or np.nan for r in rows], 0.2, label="tuned fixed-point law (linear)")
    bars.bar(x + 0.1, [r.lqr_settling_s for r in rows], 0.2, label="full-state LQR")
    bars.bar(x + 0.3, [r.settling_bound_s for r in rows], 0.2, label="goal bound", color="0.7")
    bars.set_xticks(x, [f"{r.length_m:g} m" for r in rows])
    bars.set_ylabel("2 % settling [s]")
    bars.legend(fontsize=8)
    for i, r in enumerate(rows):
        ax = fig.add_subplot(grid[1 + i // 2, i % 2])
        if r.tail:
            ax.plot(r.tail["time_s"], r.tail["reference_rad"], "k--", lw=0.8)
            ax.plot(r.tail["time_s"], r.tail["tip_rad"], lw=1.0)
        ax.set_title(f"L = {r.length_m:g} m, seed 0, end of the run", fontsize=9)
        ax.set_ylabel("tip [rad]")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def row_from_dict(data: dict[str, Any]) -> GoalRow:
    """A ``GoalRow`` back from ``GoalRow.as_dict`` (derived keys ignored)."""

    def run_score(value: dict[str, Any] | None) -> RunScore | None:
        return None if value is None else RunScore(**value)

    return GoalRow(
        length_m=data["length_m"], gauges=data["gauges"], settings=data["settings"],
        law_settling_s=data["law_settling_s"], lqr_settling_s=data["lqr_settling_s"],
        seeds=[run_score(s) for s in data["seeds"]],
        variants={k: run_score(v) for k, v in data["variants"].items()},
        undamped=run_score(data.get("undamped")), float_fixed_rms_pct=data.get("float_fixed_rms_pct"),
        tail=data.get("tail", {}), cost=data.get("cost", "extended"), law_run=run_score(data.get("law_run")),
        design=data.get("design", {}),
    )
