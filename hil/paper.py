"""The paper's simulation experiments (Register, Book & Alford, section 3, Figs. 5-8) as cases.

Each ``PaperCase`` is one caption: beam length, plant damping, cost weights Q, R, S (with
C1B = C2B = 1), the learning rate tuned here, reference and duration, and what the paper says
happens. ``run_paper_suite`` runs them through ``hil.simulate`` (RK4, 0.25 ms sub-steps, 8 ms
control). ``fixed_point_radius`` is the linear check behind the results: the learning rule's
fixed point dJ/dtau = 0 is the PD law tau = Kp e - Kd v with Kp = Q C2B / R and
Kd = kappa S C1B / R, and its sampled closed loop with the plant is stable or not.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexsim.gauge import tip_gains
from flexsim.params import BeamParams
from hil.plant import Plant, PlantConfig
from hil.simulate import SimResult, SimSettings, simulate

TORQUE_LIMIT_NM = 2.0
"""|torque| limit [N*m]: above Q e_max / R (1 N*m for the 0.5 rad step, Q = R = 1)."""

COMMON_CONTROLLER_SETTINGS = {
    "c1b": 1.0,
    "c2b": 1.0,
    "torque_limit_nm": TORQUE_LIMIT_NM,
    "velocity_scale_rad_s": 5.0,
    "init_weight_scale": 0.5,
    "velocity_estimator": "tustin",
    "cost": "paper",
}
"""Controller settings shared by every case (the paper: C1B = C2B = 1, plant unknown, Eq. 5
velocity, Eq. 4 cost)."""

LEARNING_RATE_GRID = (0.02, 0.05, 0.1, 0.2)
"""The bounded learning-rate sweep of ``tune_learning_rate``."""

TUNING_TAIL_S = 10.0
"""Tuning score: RMS tip error [rad] over the last this many seconds (one square-wave period)."""


@dataclass(frozen=True)
class PaperCase:
    """One experiment of the paper (SI units).

    name: short id (``fig6``). figure: the paper's figure ("Fig. 6", or "" when none).
    length_m: beam length. modal_damping: damping ratio of every flexible mode [-].
    hub_friction_nms: viscous hub friction [N*m*s/rad]. q, r, s: cost weights of Eq. 4.
    learning_rate: tuned here (``tune_learning_rate``, recorded by hand in ``PAPER_CASES``).
    paper_converges: what the paper reports. paper_claim: its words, briefly.
    reference: reference spec. duration_s: learning run length [s].
    """

    name: str
    figure: str
    length_m: float
    modal_damping: float
    hub_friction_nms: float
    q: float
    r: float
    s: float
    learning_rate: float
    paper_converges: bool
    paper_claim: str
    reference: str = "square:0.5:10"
    duration_s: float = 100.0

    def sim_settings(
        self,
        fidelity: str = "exact",
        controller: str = "float",
        velocity_weight: str = "s",
        learning_rate: float | None = None,
        duration_s: float | None = None,
    ) -> SimSettings:
        """The ``SimSettings`` of this case (optionally another learning rate / duration)."""
        beam = BeamParams(
            length_m=self.length_m, modal_damping=self.modal_damping, hub_friction_nms=self.hub_friction_nms
        )
        plant = PlantConfig(beam=beam, fidelity=fidelity, torque_limit_nm=TORQUE_LIMIT_NM)
        settings = COMMON_CONTROLLER_SETTINGS | {
            "q": self.q,
            "r": self.r,
            "s": self.s,
            "velocity_weight": velocity_weight,
            "learning_rate": self.learning_rate if learning_rate is None else learning_rate,
        }
        return SimSettings(
            plant=plant,
            controller=controller,
            controller_settings=settings,
            reference=self.reference,
            duration_s=self.duration_s if duration_s is None else duration_s,
        )


FIG8_GAINS = {"q": 0.15, "r": 1.6, "s": 0.25}

FIG5_MODAL_DAMPING = 0.2
FIG5_HUB_FRICTION_NMS = 0.3
"""Plant damping of the Fig. 5 case (the paper gives none; see ``damping_study``)."""

PAPER_CASES: tuple[PaperCase, ...] = (
    PaperCase("fig5", "Fig. 5", 0.4, FIG5_MODAL_DAMPING, FIG5_HUB_FRICTION_NMS, 1.0, 1.0, 0.0, 0.02, True,
              "with plant damping, S = 0 (the method of [7]) converges"),
    PaperCase("fig5_undamped", "", 0.4, 0.0, 0.0, 1.0, 1.0, 0.0, 0.1, False,
              "no damping and S = 0: no Q, R, learning rate found that converges"),
    PaperCase("fig6", "Fig. 6", 0.4, 0.0, 0.0, 1.0, 1.0, 0.2, 0.1, True,
              "no damping, S = 0.2: the modified cost converges"),
    PaperCase("fig7", "Fig. 7", 0.8, 0.0, 0.0, 0.25, 1.0, 0.175, 0.05, True,
              "0.8 m, no damping: works relatively well"),
    PaperCase("fig8", "Fig. 8", 1.2, 0.0, 0.0, **FIG8_GAINS, learning_rate=0.1, paper_converges=True,
              paper_claim="1.2 m, no damping: works relatively well (up to about 1.2 m)"),
    PaperCase("long_1.4", "", 1.4, 0.0, 0.0, **FIG8_GAINS, learning_rate=0.02, paper_converges=False,
              paper_claim="beyond about 1.2 m ANN control fails"),
    PaperCase("long_1.6", "", 1.6, 0.0, 0.0, **FIG8_GAINS, learning_rate=0.1, paper_converges=False,
              paper_claim="beyond about 1.2 m ANN control fails"),
    PaperCase("long_2.0", "", 2.0, 0.0, 0.0, **FIG8_GAINS, learning_rate=0.1, paper_converges=False,
              paper_claim="beyond about 1.2 m ANN control fails"),
)


def case_by_name(name: str) -> PaperCase:
    """The case called ``name`` (``ValueError`` listing the names)."""
    for case in PAPER_CASES:
        if case.name == name:
            return case
    raise ValueError(f"paper case {name!r} is unknown; choose one of {', '.join(c.name for c in PAPER_CASES)}")


@dataclass
class CaseResult:
    """A finished case: the case, how it was run and the simulation (trajectory, metrics)."""

    case: PaperCase
    fidelity: str
    controller: str
    velocity_weight: str
    sim: SimResult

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
) -> CaseResult:
    """Simulate one case (see ``PaperCase.sim_settings`` for the arguments)."""
    settings = case.sim_settings(fidelity, controller, velocity_weight, learning_rate, duration_s)
    return CaseResult(case, fidelity, controller, velocity_weight, simulate(settings))


def run_paper_suite(
    fidelity: str = "exact",
    controller: str = "float",
    velocity_weight: str = "s",
    cases: tuple[PaperCase, ...] = PAPER_CASES,
) -> list[CaseResult]:
    """Run every case in ``cases`` (one process, one after the other)."""
    return [run_case(case, fidelity, controller, velocity_weight) for case in cases]


def tail_rms_rad(sim: SimResult, tail_s: float) -> float:
    """RMS of reference - tip [rad] over the last ``tail_s`` seconds of a run (inf if not finite)."""
    time_s = sim.trajectory.array("time_s")
    tail = time_s >= time_s[-1] - tail_s
    error = sim.trajectory.array("reference_rad")[tail] - sim.trajectory.array("tip_rad")[tail]
    value = float(np.sqrt(np.mean(error**2)))
    return value if np.isfinite(value) else float("inf")


def half_period_rms_rad(sim: SimResult) -> np.ndarray:
    """RMS tip error [rad] of each reference step segment (half-period of a square wave), in order."""
    time_s = sim.trajectory.array("time_s")
    error = sim.trajectory.array("reference_rad") - sim.trajectory.array("tip_rad")
    starts = [int(np.searchsorted(time_s, step.start_s)) for step in sim.metrics.steps] + [len(time_s)]
    return np.array([np.sqrt(np.mean(error[a:b] ** 2)) for a, b in zip(starts[:-1], starts[1:])])


def tune_learning_rate(
    case: PaperCase, fidelity: str = "exact", grid: tuple[float, ...] = LEARNING_RATE_GRID
) -> tuple[float, list[tuple[float, bool, float]]]:
    """Sweep ``grid``; best = converged first, then smallest tail RMS. Returns (best, rows).

    rows: (learning rate, converged, tail RMS error [rad]) per grid point.
    """
    rows = []
    for rate in grid:
        result = run_case(case, fidelity, learning_rate=rate)
        rows.append((rate, result.sim.metrics.converged, result.tail_rms_rad))
    best = max(rows, key=lambda row: (row[1], -row[2]))
    return best[0], rows


def fixed_point_gains(case: PaperCase, velocity_weight: str = "s", period_s: float = 0.008) -> tuple[float, float]:
    """(Kp [N*m/rad], Kd [N*m*s/rad]) of the PD law at the learning rule's fixed point dJ/dtau = 0.

    dJ/dtau = -Q C2B e + R tau + kappa S C1B v = 0  ->  tau = (Q C2B / R) e - (kappa S C1B / R) v,
    kappa = 1 ("s") or 2/T ("2s/T", Eq. 9 as printed).
    """
    kappa = 1.0 if velocity_weight == "s" else 2.0 / period_s
    c1b, c2b = COMMON_CONTROLLER_SETTINGS["c1b"], COMMON_CONTROLLER_SETTINGS["c2b"]
    return case.q * c2b / case.r, kappa * case.s * c1b / case.r


def fixed_point_radius(case: PaperCase, fidelity: str = "exact", velocity_weight: str = "s") -> float:
    """Largest |eigenvalue| of the sampled loop: plant + Tustin estimator + the fixed-point PD law.

    The controller's view: tip = hub + g * strain (one gauge, ``flexsim.gauge.tip_gains``),
    v from Eq. 5, tau_k = Kp (r - tip_k) - Kd v_k held over the period; no torque limit. The
    Tustin estimator's own pole at z = -1 (which no feedback moves: the sampled rigid-body channel
    has its zero there) is left out. Below 1: stable; above 1: the learned law cannot settle.
    """
    beam = BeamParams(length_m=case.length_m, modal_damping=case.modal_damping, hub_friction_nms=case.hub_friction_nms)
    plant = Plant(PlantConfig(beam=beam, fidelity=fidelity))
    ss, phi, gamma = plant.model.ss, plant.integrator.phi, plant.integrator.gamma
    period_s = plant.config.period_s
    hub = ss.c[ss.output_index("hub_angle_rad")]
    tip = hub + tip_gains(plant.model)[0] * ss.c[ss.output_index("strain_0")]
    kp, kd = fixed_point_gains(case, velocity_weight, period_s)
    n = ss.n_states
    # augmented state [x, x0]: v = -2 x0 + (2/T) hub x; x0' = -x0 + (2/T) hub x; tau = -kp tip x - kd v
    a = np.zeros((n + 1, n + 1))
    a[:n, :n] = phi
    a[n, :n] = 2.0 / period_s * hub
    a[n, n] = -1.0
    gain = np.concatenate([-kp * tip - kd * 2.0 / period_s * hub, [2.0 * kd]])
    eigenvalues = np.linalg.eigvals(a + np.outer(np.append(gamma, 0.0), gain))
    eigenvalues = eigenvalues[np.abs(eigenvalues + 1.0) > 1e-6]
    return float(np.max(np.abs(eigenvalues)))


def with_damping(case: PaperCase, modal_damping: float, hub_friction_nms: float) -> PaperCase:
    """A copy of ``case`` on a plant with other damping."""
    return dataclasses.replace(case, modal_damping=modal_damping, hub_friction_nms=hub_friction_nms)


DAMPING_GRID = ((0.0, 0.0), (0.2, 0.0), (0.5, 0.0), (0.0, 0.1), (0.05, 0.3), (0.2, 0.3), (0.05, 1.0))
"""(modal damping ratio, hub friction [N*m*s/rad]) pairs of ``damping_study``."""


def damping_study(
    fidelity: str = "exact", grid: tuple[tuple[float, float], ...] = DAMPING_GRID
) -> list[tuple[float, float, CaseResult]]:
    """The Fig. 5 case (S = 0) on plants with the damping pairs of ``grid``."""
    fig5 = case_by_name("fig5")
    return [(zeta, b, run_case(with_damping(fig5, zeta, b), fidelity)) for zeta, b in grid]


@dataclass
class PaperReport:
    """Everything ``docs/paper-reproduction.md`` shows (see ``build_report``).

    results: the suite on ``fidelity`` with ``controller``. other_fidelity: the same cases on the
    other model fidelity. other_controller: verdicts of the other ANN twin (float/fixed).
    damping: ``damping_study`` per fidelity. eq9: the Fig. 6 case with ``velocity_weight="2s/T"``.
    """

    fidelity: str
    controller: str
    results: list[CaseResult]
    other_fidelity: list[CaseResult]
    other_controller: list[CaseResult]
    damping: dict[str, list[tuple[float, float, CaseResult]]]
    eq9: CaseResult


def other_fidelity(fidelity: str) -> str:
    """The fidelity that is not ``fidelity`` ("exact" <-> "paper")."""
    return "paper" if fidelity == "exact" else "exact"


def build_report(fidelity: str = "exact", controller: str = "float") -> PaperReport:
    """Run the suite and the side studies behind the reproduction report."""
    other_kind = "fixed" if controller == "float" else "float"
    return PaperReport(
        fidelity=fidelity,
        controller=controller,
        results=run_paper_suite(fidelity, controller),
        other_fidelity=run_paper_suite(other_fidelity(fidelity), controller),
        other_controller=run_paper_suite(fidelity, other_kind),
        damping={f: damping_study(f) for f in (fidelity, other_fidelity(fidelity))},
        eq9=run_case(case_by_name("fig6"), fidelity, controller, velocity_weight="2s/T"),
    )


def figure_name(case: PaperCase) -> str:
    """File name of a case's figure (``paper_<name>.png``)."""
    return f"paper_{case.name.replace('.', '_')}.png"


def write_figures(results: list[CaseResult], directory: Path) -> list[Path]:
    """Tip/hub angle and torque vs time per case, as ``directory/paper_<case>.png``."""
    from hil.plots import plot_run  # matplotlib only when plotting

    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for result in results:
        case = result.case
        title = f"{case.figure or case.name}: L = {case.length_m:g} m, Q = {case.q:g}, R = {case.r:g}, S = {case.s:g}"
        title += f" ({result.fidelity}, {result.controller})"
        paths.append(plot_run(result.sim.trajectory, directory / figure_name(case), title))
    return paths


def _verdict(converged: bool) -> str:
    return "yes" if converged else "no"


def _optional(value: float | None, fmt: str) -> str:
    return "—" if value is None else format(value, fmt)


def results_table(report: PaperReport) -> str:
    """The Markdown table of the suite (one row per case)."""
    head = (
        f"| case | L [m] | ζ | b [N·m·s] | Q | R | S | lr | paper | converged ({report.fidelity}, {report.controller}) "
        f"| {report.other_controller[0].controller} | {other_fidelity(report.fidelity)} model | overshoot [%] "
        "| settling [s] | ss error [rad] | tail RMS [rad] | peak τ [N·m] | PD fixed point max|z| |\n"
        + "|---" * 18 + "|\n"
    )
    rows = []
    for result, other_f, other_c in zip(report.results, report.other_fidelity, report.other_controller):
        case, m = result.case, result.sim.metrics
        rows.append(
            f"| {case.figure or case.name} | {case.length_m:g} | {case.modal_damping:g} | {case.hub_friction_nms:g} "
            f"| {case.q:g} | {case.r:g} | {case.s:g} | {case.learning_rate:g} | {_verdict(case.paper_converges)} "
            f"| **{_verdict(m.converged)}** | {_verdict(other_c.sim.metrics.converged)} "
            f"| {_verdict(other_f.sim.metrics.converged)} | {m.overshoot_pct:.0f} "
            f"| {_optional(m.settling_time_s, '.2f')} | {m.steady_state_error_rad:+.4f} | {result.tail_rms_rad:.4f} "
            f"| {m.peak_torque_nm:.2f} | {fixed_point_radius(case, report.fidelity):.5f} |"
        )
    return head + "\n".join(rows) + "\n"


def damping_table(report: PaperReport) -> str:
    """The Markdown table of the Fig. 5 damping study, one column per fidelity."""
    fidelities = list(report.damping)
    head = "| ζ (every flexible mode) | hub friction b [N·m·s/rad] | " + " | ".join(
        f"{f}: converged, overshoot [%]" for f in fidelities
    ) + " |\n" + "|---" * (2 + len(fidelities)) + "|\n"
    rows = []
    for index, (zeta, b, _) in enumerate(report.damping[fidelities[0]]):
        cells = []
        for f in fidelities:
            m = report.damping[f][index][2].sim.metrics
            cells.append(f"{_verdict(m.converged)}, {m.overshoot_pct:.0f}")
        rows.append(f"| {zeta:g} | {b:g} | " + " | ".join(cells) + " |")
    return head + "\n".join(rows) + "\n"


def _claim(result: CaseResult) -> str:
    """'holds' / 'does not hold': the simulated verdict against what the paper reports."""
    return "holds" if result.sim.metrics.converged == result.case.paper_converges else "does not hold"


def _summary(result: CaseResult) -> str:
    m = result.sim.metrics
    return (
        f"converged = {_verdict(m.converged)}, last-step overshoot {m.overshoot_pct:.0f} %, "
        f"settling {_optional(m.settling_time_s, '.2f')} s, tail RMS {result.tail_rms_rad:.3f} rad"
    )


def _failed(results: list[CaseResult]) -> str:
    names = [r.case.figure or r.case.name for r in results if _claim(r) == "does not hold"]
    return ", ".join(names) or "none"


def render_markdown(report: PaperReport, figure_dir: str = "figures") -> str:
    """``docs/paper-reproduction.md``: tables, figures, the paper's claims checked, the findings."""
    by_name = {r.case.name: r for r in report.results}
    other = {r.case.name: r for r in report.other_fidelity}
    fig6 = case_by_name("fig6")
    kp6, kd6 = fixed_point_gains(fig6, "s")
    _, kd6_eq9 = fixed_point_gains(fig6, "2s/T")
    rigid_inertia = BeamParams(length_m=fig6.length_m).rigid_inertia_kgm2
    zeta6 = kd6 / (2.0 * np.sqrt(kp6 * rigid_inertia))
    f, of = report.fidelity, other_fidelity(report.fidelity)
    claims = "\n".join(
        f"- **{r.case.figure or r.case.name}** ({r.case.paper_claim}): {_claim(r)} on the {f} model — "
        f"{_summary(r)}; on the {of} model converged = {_verdict(other[r.case.name].sim.metrics.converged)}."
        for r in report.results
    )
    figures = "\n".join(
        f"![{r.case.figure or r.case.name}]({figure_dir}/{figure_name(r.case)})" for r in report.results
    )
    settings = ", ".join(f"`{k} = {v:g}`" for k, v in COMMON_CONTROLLER_SETTINGS.items())
    return f"""# Reproducing the paper's simulations (section 3, Figs. 5–8)

Generated by `flexlink paper --out docs` (fidelity `{f}`, controller `{report.controller}`; add
`--fidelity paper` for the paper's own model). Every case: square wave `square:0.5:10`, 100 s of
online learning from random weights, RK4 plant with 0.25 ms sub-steps, 8 ms control, the tip from
one strain gauge at ξ = 0.05, Tustin hub velocity (Eq. 5), `velocity_weight = "s"`. Shared
settings: {settings}. The learning rate per case is the best of the sweep {LEARNING_RATE_GRID}
(`flexlink paper --tune`: converged first, then the smallest RMS tip error over the last 10 s).
"converged" is `hil.metrics`' verdict: the last two steps settle in the 2 % band with a
steady-state error within 2 % of the step.

## Results

{results_table(report)}
ζ: modal damping ratio of every flexible mode; b: viscous hub friction. "PD fixed point max|z|":
the learning rule is driven to dJ/dτ = 0, i.e. τ = (Q·C2B/R)·e − (κ·S·C1B/R)·v — a PD law on the
gauge tip estimate and the Tustin hub velocity. The column is the largest closed-loop eigenvalue
magnitude of that law on the sampled {f} plant (`hil.paper.fixed_point_radius`, the estimator's
own pole at z = −1 left out): above 1 the law the network is taught is itself unstable.

{figures}

## Which of the paper's claims hold

{claims}

## The two model fidelities

At 0.4 m the consistent (`exact`) model's first flexible mode is at 2.20 Hz, the paper's Eq. 3 puts
it at 7.33 Hz (`docs/model.md`). With Q = R = 1 the fixed-point law has Kp = {kp6:g} N·m/rad and a
rigid-body closed-loop frequency of sqrt(Kp/J) / 2π = {np.sqrt(kp6 / rigid_inertia) / (2 * np.pi):.2f} Hz
(J = {rigid_inertia:.4f} kg·m²): on the exact plant that is too close to the first mode, and the PD
fixed point of Fig. 6 is unstable (max|z| = {fixed_point_radius(fig6, 'exact'):.5f}), so the network
settles into a bounded oscillation with ≈ {by_name['fig6'].sim.metrics.overshoot_pct if f == 'exact' else other['fig6'].sim.metrics.overshoot_pct:.0f} % overshoot instead of
converging. On the paper's stiffer model the same law is stable (max|z| = {fixed_point_radius(fig6, 'paper'):.5f})
and Fig. 6 converges. Figs. 7 and 8 use smaller Kp, and their fixed points are stable on both.

## The damping Fig. 5 needs

The paper does not say what damping Fig. 5's plant has. With S = 0 the cost has no damping term,
so the plant must supply it. The Fig. 5 case (Q = R = 1, S = 0, learning rate
{case_by_name('fig5').learning_rate:g}) on plants with modal damping ζ and hub friction b:

{damping_table(report)}
Modal damping alone does not make the S = 0 controller converge on either model (the tip-error
law has no velocity term, and damping the flexible modes leaves the rigid mode undamped); viscous
**hub friction** does: about b = 0.1 N·m·s/rad on the paper model, and b = 0.3 N·m·s/rad together
with ζ ≈ 0.2 (or b ≈ 1 alone) on the exact one. The suite's Fig. 5 uses ζ = {FIG5_MODAL_DAMPING:g},
b = {FIG5_HUB_FRICTION_NMS:g} N·m·s/rad. Hub friction b plays the role S·C1B plays in the
modified cost (Kd = κ·S/R): both are a torque against hub velocity — which is the paper's point.

## The velocity weight: "s" versus "2s/T" (Eq. 9 as printed)

Differentiating Eq. 4 with Eq. 7 gives ∂v̂_k/∂τ_(k-1) = (2/T)·C1B, which is how Eq. 9 gets its 2/T.
The two switches teach the network the fixed points Kd = S/R = {kd6:g} N·m·s/rad ("s") and
Kd = (2/T)·S/R = {kd6_eq9:g} N·m·s/rad ("2s/T") on the 0.4 m beam. With "s" the rigid-body damping
ratio is Kd / (2·sqrt(Kp·J)) = {zeta6:.2f} — the "adjustable closed-loop damping" the paper
describes; with "2s/T" it is {zeta6 * kd6_eq9 / kd6:.0f}, and with the Tustin estimator's gain of
2/T at high frequency the sampled PD loop is violently unstable (max|z| =
{fixed_point_radius(fig6, f, '2s/T'):.1f}); the torque limit keeps it bounded. The Fig. 6 case with
"2s/T": {_summary(report.eq9)}. So "s" behaves like the paper's figures; read literally, Eq. 9 mixes
a per-sample derivative into a cost whose other terms are per-second, and C1B = 1 ("plant
unknown") does not undo the 2/T. `ControllerConfig.velocity_weight` keeps both.

## What does not reproduce, and why

- Claims that do not hold on the {f} model: {_failed(report.results)}; on the {of} model:
  {_failed(report.other_fidelity)}. Fig. 6 on the consistent model fails for the reason in "The
  two model fidelities"; Fig. 7 there misses the verdict narrowly (2 % band, see the table).
- The failure beyond 1.2 m holds, as a steady tip error that grows with length (Fig. 8 gains),
  not as divergence of the learning. A manual check with `tip_source="truth"` (simulation only,
  not part of this suite) still does not converge at 1.4 or 2.0 m, but at 2.0 m it removes most
  of the steady error: the single gauge (the paper's Fig. 9 argument) is a large part of the
  failure at 2 m, not all of it — as the paper says of its own exact-tip runs. The consistent
  model has no critical length (`docs/model.md`), so nothing changes abruptly at 1.2 m.
- The learned torque chatters (the Tustin estimator's pole at z = −1 and per-sample learning);
  the paper shows tip angles only.

## Regenerate

```sh
flexlink paper --out docs                 # this page and docs/figures/paper_*.png (exact model)
flexlink paper --fidelity paper --json    # the suite on the paper's Eq. 3 model, as JSON
flexlink paper --tune                     # the learning-rate sweep behind the lr column
```
"""
