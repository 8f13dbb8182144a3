"""``docs/paper-reproduction.md`` and its figures from a ``PaperReport``: tables, claims, findings."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexsim.params import BeamParams
from hil.studies.fixed_point import fixed_point_gains, fixed_point_radius
from hil.studies.paper import CaseResult, PaperReport, other_fidelity
from hil.studies.paper_cases import (
    COMMON_CONTROLLER_SETTINGS,
    FIG5_HUB_FRICTION_NMS,
    FIG5_MODAL_DAMPING,
    LEARNING_RATE_GRID,
    PaperCase,
    case_by_name,
)


def figure_name(case: PaperCase) -> str:
    """File name of a case's figure (``paper_<name>.png``)."""
    return f"paper_{case.name.replace('.', '_')}.png"


def write_figures(results: list[CaseResult], directory: Path) -> list[Path]:
    """Tip/hub angle and torque vs time per case, as ``directory/paper_<case>.png``."""
    from hil.core.plots import plot_run  # matplotlib only when plotting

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
"converged" is `hil.core.metrics`' verdict: the last two steps settle in the 2 % band with a
steady-state error within 2 % of the step.

## Results

{results_table(report)}
ζ: modal damping ratio of every flexible mode; b: viscous hub friction. "PD fixed point max|z|":
the learning rule is driven to dJ/dτ = 0, i.e. τ = (Q·C2B/R)·e − (κ·S·C1B/R)·v — a PD law on the
gauge tip estimate and the Tustin hub velocity. The column is the largest closed-loop eigenvalue
magnitude of that law on the sampled {f} plant (`hil.studies.fixed_point.fixed_point_radius`, the estimator's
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
