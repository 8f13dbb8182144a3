"""The paper suite: run the cases of ``hil.studies.paper_cases`` and the side studies of the report.

``run_paper_suite`` runs them through ``hil.studies.simulate`` (RK4, 0.25 ms sub-steps, 8 ms
control); ``tune_learning_rate`` sweeps a case's learning rate; ``damping_study`` runs Fig. 5 on
plants with other damping; ``build_report`` gathers what ``docs/paper-reproduction.md`` shows
(rendered by ``hil.studies.paper_report``), optionally with every case rerun over a long horizon
(e.g. 1,000 s: does a case that converged at 100 s stay converged?).

``progress`` arguments are factories ``progress(label) -> on_step(k, total)`` (e.g.
``hil.core.progress.ProgressBar``), called once per run with the case's name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hil.core.settings import SimResult
from hil.studies.paper_cases import (
    DAMPING_GRID,
    LEARNING_RATE_GRID,
    PAPER_CASES,
    TUNING_TAIL_S,
    PaperCase,
    case_by_name,
    with_damping,
)
from hil.studies.simulate import simulate
from hil.studies.tune import sweep_learning_rate, tail_rms_rad

Progress = Callable[[str], Callable[[int, int], None] | None]
"""A factory of per-run ``on_step(k, total)`` callbacks, given the run's label."""


@dataclass
class CaseResult:
    """A finished case: the case, how it was run and the simulation (trajectory, metrics)."""

    case: PaperCase
    fidelity: str
    controller: str
    velocity_weight: str
    sim: SimResult
    sensing: str = "realistic"

    @property
    def tail_rms_rad(self) -> float:
        """RMS tip error [rad] over the last ``TUNING_TAIL_S`` (the learned behaviour)."""
        return tail_rms_rad(self.sim, TUNING_TAIL_S)

    def as_dict(self) -> dict:
        """JSON-ready summary: the case, its settings and the metrics (steps left out)."""
        metrics = self.sim.metrics.as_dict()
        metrics.pop("steps")
        return {
            "case": self.case.name,
            "figure": self.case.figure,
            "length_m": self.case.length_m,
            "modal_damping": self.case.modal_damping,
            "hub_friction_nms": self.case.hub_friction_nms,
            "q": self.case.q,
            "r": self.case.r,
            "s": self.case.s,
            "learning_rate": self.sim.controller_config.learning_rate,
            "fidelity": self.fidelity,
            "controller": self.controller,
            "velocity_weight": self.velocity_weight,
            "sensing": self.sensing,
            "encoder_counts_per_rev": self.sim.settings.plant.encoder_counts_per_rev,
            "paper_converges": self.case.paper_converges,
            "tail_rms_rad": self.tail_rms_rad,
            **metrics,
        }


def run_case(
    case: PaperCase,
    fidelity: str = "exact",
    controller: str = "float",
    velocity_weight: str = "s",
    learning_rate: float | None = None,
    duration_s: float | None = None,
    on_step: Callable[[int, int], None] | None = None,
    sensing: str = "realistic",
) -> CaseResult:
    """Simulate one case (see ``PaperCase.sim_settings`` for the arguments); ``on_step`` as in ``simulate``."""
    settings = case.sim_settings(fidelity, controller, velocity_weight, learning_rate, duration_s, sensing)
    return CaseResult(case, fidelity, controller, velocity_weight, simulate(settings, on_step), sensing)


def run_paper_suite(
    fidelity: str = "exact",
    controller: str = "float",
    velocity_weight: str = "s",
    cases: tuple[PaperCase, ...] = PAPER_CASES,
    duration_s: float | None = None,
    progress: Progress | None = None,
    sensing: str = "realistic",
) -> list[CaseResult]:
    """Run every case in ``cases`` (one process, one after the other), each for ``duration_s`` (None: the case's),
    measured with ``sensing`` (``hil.studies.paper_cases.SENSINGS``)."""
    return [run_case(case, fidelity, controller, velocity_weight, duration_s=duration_s,
                     on_step=_on_step(progress, f"{case.name} ({fidelity}, {controller}, {sensing} sensing)"),
                     sensing=sensing)
            for case in cases]


def _on_step(progress: Progress | None, label: str) -> Callable[[int, int], None] | None:
    return None if progress is None else progress(label)


def half_period_rms_rad(sim: SimResult) -> np.ndarray:
    """RMS tip error [rad] of each reference step segment (half-period of a square wave), in order."""
    time_s = sim.trajectory.array("time_s")
    error = sim.trajectory.array("reference_rad") - sim.trajectory.array("tip_rad")
    starts = [int(np.searchsorted(time_s, step.start_s)) for step in sim.metrics.steps] + [len(time_s)]
    return np.array([np.sqrt(np.mean(error[a:b] ** 2)) for a, b in zip(starts[:-1], starts[1:])])


def tune_learning_rate(
    case: PaperCase, fidelity: str = "exact", grid: tuple[float, ...] = LEARNING_RATE_GRID, sensing: str = "realistic"
) -> tuple[float, list[tuple[float, bool, float]]]:
    """The tuner's learning-rate sweep (``hil.studies.tune.sweep_learning_rate``) on one case with ``sensing``.
    Returns (best, rows).

    rows: (learning rate, converged (None: too short), RMS tip error over the last ``TUNING_TAIL_S`` [rad]) per grid point.
    """
    return sweep_learning_rate(lambda rate: run_case(case, fidelity, learning_rate=rate, sensing=sensing).sim, grid,
                               TUNING_TAIL_S)


def damping_study(
    fidelity: str = "exact", grid: tuple[tuple[float, float], ...] = DAMPING_GRID, progress: Progress | None = None
) -> list[tuple[float, float, CaseResult]]:
    """The Fig. 5 case (S = 0) on plants with the damping pairs of ``grid``."""
    fig5 = case_by_name("fig5")
    return [(zeta, b, run_case(with_damping(fig5, zeta, b), fidelity,
                               on_step=_on_step(progress, f"fig5 zeta={zeta:g} b={b:g} ({fidelity})")))
            for zeta, b in grid]


@dataclass
class PaperReport:
    """Everything ``docs/paper-reproduction.md`` shows (see ``build_report``).

    results: the suite on ``fidelity`` with ``controller`` and realistic sensing. paper_sensing: the same
    suite with the paper's sensing (ideal measurements, ``paper_cases.SENSINGS``; the float ANN, the paper's).
    other_fidelity: the same cases on the
    other model fidelity. other_controller: verdicts of the other ANN twin (float/fixed).
    damping: ``damping_study`` per fidelity. eq9: the Fig. 6 case with ``velocity_weight="2s/T"``.
    long_horizon: ``results`` rerun for ``long_horizon_s`` (empty when not asked for).
    """

    fidelity: str
    controller: str
    results: list[CaseResult]
    other_fidelity: list[CaseResult]
    other_controller: list[CaseResult]
    damping: dict[str, list[tuple[float, float, CaseResult]]]
    eq9: CaseResult
    long_horizon: list[CaseResult]
    long_horizon_s: float | None
    paper_sensing: list[CaseResult]


def other_fidelity(fidelity: str) -> str:
    """The fidelity that is not ``fidelity`` ("exact" <-> "paper")."""
    return "paper" if fidelity == "exact" else "exact"


def build_report(fidelity: str = "exact", controller: str = "float", long_horizon_s: float | None = None,
                 progress: Progress | None = None) -> PaperReport:
    """Run the suite and the side studies behind the reproduction report (and the long-horizon reruns if asked)."""
    other_kind = "fixed" if controller == "float" else "float"
    long_horizon = [] if long_horizon_s is None else run_paper_suite(fidelity, controller, duration_s=long_horizon_s,
                                                                     progress=progress)
    return PaperReport(
        fidelity=fidelity,
        controller=controller,
        results=run_paper_suite(fidelity, controller, progress=progress),
        other_fidelity=run_paper_suite(other_fidelity(fidelity), controller, progress=progress),
        other_controller=run_paper_suite(fidelity, other_kind, progress=progress),
        damping={f: damping_study(f, progress=progress) for f in (fidelity, other_fidelity(fidelity))},
        eq9=run_case(case_by_name("fig6"), fidelity, controller, velocity_weight="2s/T",
                     on_step=_on_step(progress, "fig6 (2s/T)")),
        long_horizon=long_horizon,
        long_horizon_s=long_horizon_s,
        paper_sensing=run_paper_suite(fidelity, "float", progress=progress, sensing="paper"),
    )
