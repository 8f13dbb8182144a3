"""``docs/paper-reproduction.md`` and its figures from a ``PaperReport``: tables, claims, findings."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexsim.params import BeamParams
from hil.core.metrics import CHATTER_FRACTION, DWELL_PEAK_TO_PEAK, SETTLING_BAND
from hil.core.reference import LONG_BEAM_M, default_reference
from hil.studies.fixed_point import fixed_point_eigenvalues, fixed_point_gains, fixed_point_radius
from hil.studies.paper import CaseResult, PaperReport, other_fidelity
from hil.studies.paper_cases import (
    COMMON_CONTROLLER_SETTINGS,
    FIG5_HUB_FRICTION_NMS,
    FIG5_MODAL_DAMPING,
    LEARNING_RATE_GRID,
    PAPER_ENCODER_COUNTS_PER_REV,
    REALISTIC_ENCODER_COUNTS_PER_REV,
    case_by_name,
)


DEFAULT_DURATION_S = 100.0
"""The suite's own run length [s]; longer runs get their duration in the figure name."""


def figure_name(result: CaseResult) -> str:
    """File name of a case's figure: ``paper_<name>.png``, ``paper_<name>_1000s.png`` for a long-horizon run."""
    duration = result.sim.settings.duration_s
    suffix = "" if duration == DEFAULT_DURATION_S else f"_{duration:g}s"
    return f"paper_{result.case.name.replace('.', '_')}{suffix}.png"


def write_figures(results: list[CaseResult], directory: Path) -> list[Path]:
    """Tip/hub angle and torque vs time per run, as ``directory/<figure_name>``."""
    from hil.core.plots import plot_run  # matplotlib only when plotting

    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for result in results:
        case = result.case
        title = f"{case.figure or case.name}: L = {case.length_m:g} m, Q = {case.q:g}, R = {case.r:g}, S = {case.s:g}"
        title += f" ({result.fidelity}, {result.controller}, {result.sim.settings.duration_s:g} s)"
        paths.append(plot_run(result.sim.trajectory, directory / figure_name(result), title))
    return paths


def _verdict(converged: bool | None) -> str:
    return "too short" if converged is None else "yes" if converged else "no"


def _optional(value: float | None, fmt: str) -> str:
    return "—" if value is None else format(value, fmt)


def results_table(report: PaperReport) -> str:
    """The Markdown table of the suite (one row per case)."""
    long = _long_by_name(report)
    long_head = f" | converged at {report.long_horizon_s:g} s" if long else ""
    head = (
        f"| case | L [m] | ζ | b [N·m·s] | Q | R | S | lr | reference | paper | paper sensing: lr | paper sensing: converged "
        "| paper sensing: dwell p-p [mrad] | paper sensing: dwell HF torque RMS [N·m] "
        f"| realistic sensing: converged ({report.fidelity}, {report.controller}, 100 s){long_head} "
        f"| {report.other_controller[0].controller} "
        f"| {other_fidelity(report.fidelity)} model | overshoot [%] | settling [s] | dwell p-p [mrad] "
        "| dwell HF torque RMS [N·m] | tail RMS [rad] | peak τ [N·m] | PD fixed point max\\|z\\| |\n"
        + "|---" * (24 + bool(long)) + "|\n"
    )
    rows = []
    ideal = _by_name(report.paper_sensing)
    for result, other_f, other_c in zip(report.results, report.other_fidelity, report.other_controller):
        case, m = result.case, result.sim.metrics
        last = m.steps[-1]
        p_last = ideal[case.name].sim.metrics.steps[-1]
        long_cell = f" | **{_verdict(long[case.name].sim.metrics.converged)}**" if long else ""
        rows.append(
            f"| {case.figure or case.name} | {case.length_m:g} | {case.modal_damping:g} | {case.hub_friction_nms:g} "
            f"| {case.q:g} | {case.r:g} | {case.s:g} | {case.learning_rate:g} | `{result.sim.settings.reference}` "
            f"| {_verdict(case.paper_converges)} | {case.learning_rate_for('paper'):g} "
            f"| **{_verdict(ideal[case.name].sim.metrics.converged)}** "
            f"| {_optional(_milli(p_last.dwell_peak_to_peak_rad), '.1f')} "
            f"| {_optional(p_last.dwell_torque_hf_rms_nm, '.3f')} | **{_verdict(m.converged)}**{long_cell} "
            f"| {_verdict(other_c.sim.metrics.converged)} | {_verdict(other_f.sim.metrics.converged)} "
            f"| {m.overshoot_pct:.0f} | {_optional(m.settling_time_s, '.2f')} "
            f"| {_optional(_milli(last.dwell_peak_to_peak_rad), '.1f')} | {_optional(last.dwell_torque_hf_rms_nm, '.3f')} "
            f"| {result.tail_rms_rad:.4f} | {m.peak_torque_nm:.2f} | {fixed_point_radius(case, report.fidelity):.5f} |"
        )
    return head + "\n".join(rows) + "\n"


def _milli(value: float | None) -> float | None:
    return None if value is None else 1e3 * value


def _long_by_name(report: PaperReport) -> dict[str, CaseResult]:
    return _by_name(report.long_horizon)


def _by_name(results: list[CaseResult]) -> dict[str, CaseResult]:
    return {r.case.name: r for r in results}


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
    """'holds' / 'does not hold' / 'not judged': the simulated verdict against what the paper reports."""
    converged = result.sim.metrics.converged
    if converged is None:
        return "not judged (run too short)"
    return "holds" if converged == result.case.paper_converges else "does not hold"


def _summary(result: CaseResult) -> str:
    m = result.sim.metrics
    return (
        f"{m.horizon}; last-step overshoot {m.overshoot_pct:.0f} %, "
        f"settling {_optional(m.settling_time_s, '.2f')} s, tail RMS {result.tail_rms_rad:.3f} rad"
    )


def _pole(z: complex, period_s: float = 0.008) -> str:
    """``0.99890 ± 0.07961j (|z| = 1.00206, 1.58 Hz)``."""
    frequency_hz = abs(np.angle(z)) / (2 * np.pi * period_s)
    pair = f"{z.real:.5f} ± {abs(z.imag):.5f}j" if abs(z.imag) > 1e-9 else f"{z.real:.5f}"
    return f"{pair} (|z| = {abs(z):.5f}, {frequency_hz:.2f} Hz)"


def physics(result: CaseResult) -> str:
    """Why a case's verdict is what it is, from its fixed-point eigenvalues and the last steps' dwell figures."""
    case, m = result.case, result.sim.metrics
    dominant = fixed_point_eigenvalues(case, result.fidelity)[0]
    radius = abs(dominant)
    judged = m.steps[-3:]
    if m.verdict == "converged":
        return f"settles: the fixed-point law is stable (slowest pole {_pole(dominant)})"
    if radius > 1.0:
        return (f"the PD law the learning rule is driven to is itself unstable on this plant: dominant pair "
                f"{_pole(dominant)}, growing with time constant {0.008 / np.log(radius):.1f} s; the network "
                "cannot settle at an unstable fixed point and ends in a bounded oscillation (the torque limit bounds it)")
    slow = -0.008 / np.log(radius)
    if m.verdict == "diverged":
        return (f"the fixed-point law is stable (slowest pole {_pole(dominant)}, time constant {slow:.1f} s), yet "
                "the run diverges: the learned law did not stay at that fixed point — the eigenvalues are a "
                "linear check about it and say nothing of where online learning on the Tustin velocity's "
                "Nyquist-rate noise takes the weights")
    reasons = [s.reason for s in judged if not s.settled]
    text = (f"the fixed-point law is stable but slow: slowest pole {_pole(dominant)}, time constant {slow:.1f} s "
            f"(≈ {4 * slow:.0f} s to the 2 % band for a pure exponential) against {_step_s(result):g}-s steps")
    chatter = max((s.dwell_torque_hf_rms_nm or 0.0) for s in judged)
    if any(s.reason.startswith("torque chatter") for s in judged):
        text += (f"; the torque chatters ({chatter:.2f} N·m RMS above ≈ 6 Hz, limit {m.chatter_limit_nm:.2f}): "
                 "the Tustin velocity (pole at z = −1) turns encoder quantisation into Nyquist-rate noise that "
                 "reaches the torque through Kd and the per-step learning")
    return text + f". The unsettled steps of the last 3: {'; '.join(reasons)}"


def _step_s(result: CaseResult) -> float:
    steps = result.sim.metrics.steps
    return steps[1].start_s - steps[0].start_s if len(steps) > 1 else result.sim.settings.duration_s


def _failed(results: list[CaseResult]) -> str:
    names = [r.case.figure or r.case.name for r in results if _claim(r) == "does not hold"]
    return ", ".join(names) or "none"


def _claim_line(report: PaperReport, result: CaseResult, other: CaseResult) -> str:
    """One claim: the paper's words, whether it holds at 100 s (and over the long horizon), and the physics."""
    case = result.case
    long = _long_by_name(report).get(case.name)
    ideal = _by_name(report.paper_sensing)[case.name]
    line = (f"- **{case.figure or case.name}** ({case.paper_claim}): with the paper's sensing **{_claim(ideal)}** "
            f"at 100 s on the {report.fidelity} model — {_summary(ideal)}; with realistic sensing **{_claim(result)}** "
            f"— {_summary(result)}")
    if long is not None:
        line += f". At {report.long_horizon_s:g} s: **{_claim(long)}** — {long.sim.metrics.horizon}"
    line += f". On the {other_fidelity(report.fidelity)} model (100 s): {_verdict(other.sim.metrics.converged)}."
    verdicts = [result] + ([long] if long is not None else [])
    if any(_claim(r) == "does not hold" for r in verdicts) or case.paper_converges:
        line += f" Why: {physics(long if long is not None else result)}."
    return line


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
    claims = "\n".join(_claim_line(report, r, other[r.case.name]) for r in report.results)
    ideal_failed = _failed(report.paper_sensing)
    figures = "\n".join(
        f"![{r.case.figure or r.case.name}, {r.sim.settings.duration_s:g} s]({figure_dir}/{figure_name(r)})"
        for r in report.results + report.long_horizon
    )
    long_failed = (f"; at {report.long_horizon_s:g} s: {_failed(report.long_horizon)}" if report.long_horizon else "")
    fig6_pair = _pole(fixed_point_eigenvalues(fig6, "exact")[0])
    long_note = (f" Every case was also rerun for {report.long_horizon_s:g} s (`--long-horizon-s`), "
                 "from the same random weights, to see whether a verdict holds over a long horizon."
                 if report.long_horizon else "")
    settings = ", ".join(f"`{k} = {v:g}`" if isinstance(v, float) else f"`{k} = {v!r}`"
                         for k, v in COMMON_CONTROLLER_SETTINGS.items())
    return f"""# Reproducing the paper's simulations (section 3, Figs. 5–8)

Generated by `flexlink paper --out docs{f" --long-horizon-s {report.long_horizon_s:g}" if report.long_horizon else ""}`
(fidelity `{f}`, controller `{report.controller}`; add `--fidelity paper` for the paper's own model).
Every case: a 0.5 rad square wave with steps long enough to settle — `{default_reference(0.4)}` (10-s
steps) up to {LONG_BEAM_M:g} m, `{default_reference(2.0)}` (20-s steps) beyond; the paper gives no
period — 100 s of online learning from random weights, RK4 plant with 0.25 ms sub-steps, 8 ms
control, the tip from one strain gauge at ξ = 0.05, the paper's own estimator and cost — Tustin hub
velocity (Eq. 5, `velocity_estimator = "tustin"`) and Eq. 4 (`cost = "paper"`, `velocity_weight = "s"`) —
not the controller's defaults (the tracking observer and the extended cost, `docs/controller.md`). Shared
settings: {settings}. The learning rate per case and sensing is the best of the sweep {LEARNING_RATE_GRID}
(`flexlink paper --tune [--sensing paper|realistic]`: converged first, then the smallest RMS tip error over the
last 20 s; the paper gives none).{long_note}

Each claim is judged twice (`flexlink paper --sensing paper|realistic|both`). **Paper sensing** is the
paper's assumption of ideal measurements: a hub encoder of {PAPER_ENCODER_COUNTS_PER_REV:,} counts per
revolution ({2e6 * np.pi / PAPER_ENCODER_COUNTS_PER_REV:.2f} µrad a count, unquantised for the Tustin estimator) and
the noise-free gauge, with the float ANN. **Realistic sensing** is this project's 14-bit encoder
({REALISTIC_ENCODER_COUNTS_PER_REV} counts, {2e3 * np.pi / REALISTIC_ENCODER_COUNTS_PER_REV:.2f} mrad a count), whose
quantisation the Tustin estimator's pole at z = −1 turns into Nyquist-rate velocity noise and torque
chatter. Both use the same plant, estimator, cost and random weights, each its own tuned learning rate;
the long-horizon, fixed-point and other-model columns are realistic sensing.

"converged" is `hil.core.metrics`' verdict (`docs/verdict.md`): each of the last 3 steps stays inside
the {SETTLING_BAND * 100:g} % band over a dwell of max(3 s, 1.5 first-mode periods) at its end, with a tip
peak-to-peak ≤ {DWELL_PEAK_TO_PEAK * 100:g} % of the step and a high-frequency torque RMS ≤
{CHATTER_FRACTION * 100:g} % of the torque limit over that dwell. The old verdict (the last sample of
each of the last two 5-s steps inside the band) passed sustained oscillations and torque chatter.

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
fixed point of Fig. 6 is unstable (dominant pair z = {fig6_pair}), so the network
settles into a bounded oscillation with ≈ {by_name['fig6'].sim.metrics.overshoot_pct if f == 'exact' else other['fig6'].sim.metrics.overshoot_pct:.0f} % overshoot instead of
converging. On the paper's stiffer model the same law is stable (max|z| = {fixed_point_radius(fig6, 'paper'):.5f}),
and there Fig. 6's verdict is "{(other if f == 'exact' else by_name)['fig6'].sim.metrics.verdict}". Figs. 7 and 8 use
smaller Kp, and their fixed points are stable on both.

## The damping Fig. 5 needs

The paper does not say what damping Fig. 5's plant has. With S = 0 the cost has no damping term,
so the plant must supply it. The Fig. 5 case (Q = R = 1, S = 0, learning rate
{case_by_name('fig5').learning_rate:g}) on plants with modal damping ζ and hub friction b:

{damping_table(report)}
Modal damping alone does not make the S = 0 controller converge on either model (the tip-error
law has no velocity term, and damping the flexible modes leaves the rigid mode undamped); viscous
**hub friction** does: about b = 0.1 N·m·s/rad on the paper model, and b = 0.3 N·m·s/rad together
with ζ ≈ 0.2 on the exact one (see the table for the other pairs). The suite's Fig. 5 uses ζ = {FIG5_MODAL_DAMPING:g},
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

- Claims that do not hold under the paper's own sensing (ideal measurements) at 100 s: {ideal_failed}.
- Claims that do not hold with realistic sensing on the {f} model at 100 s: {_failed(report.results)}{long_failed}; on the
  {of} model: {_failed(report.other_fidelity)}. Each claim above says why, from the fixed-point
  eigenvalues (`hil.studies.fixed_point.fixed_point_eigenvalues`) and the dwell figures of its last steps.
- The failure beyond 1.2 m holds at 100 s as a tip error that grows with length (Fig. 8 gains);
  the long-horizon column says whether the learning also diverges. A manual check with `tip_source="truth"` (simulation only,
  not part of this suite) still does not converge at 1.4 or 2.0 m, but at 2.0 m it removes most
  of the steady error: the single gauge (the paper's Fig. 9 argument) is a large part of the
  failure at 2 m, not all of it — as the paper says of its own exact-tip runs. The consistent
  model has no critical length (`docs/model.md`), so nothing changes abruptly at 1.2 m.
- The learned torque chatters (the Tustin estimator's pole at z = −1 and per-sample learning);
  the paper shows tip angles only.

## Regenerate

```sh
flexlink paper --out docs --long-horizon-s 1000   # this page and docs/figures/paper_*.png (exact model, both sensings)
flexlink paper --sensing paper                    # the suite with the paper's ideal measurements only
flexlink paper --case fig7 --duration-s 1000      # one case, any horizon, with its verdict line
flexlink paper --fidelity paper --json    # the suite on the paper's Eq. 3 model, as JSON
flexlink paper --tune                     # the learning-rate sweeps behind the two lr columns
```
"""
