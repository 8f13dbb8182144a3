"""``report.md`` of ``flexlink identify``: the estimates with their intervals, the validation, and the fit plots.

Figures (PNG beside the report, matplotlib, Agg): ``fit_time.png`` (measured vs model hub angle and
strain over the capture, the held-out part shaded), ``fit_residuals.png`` (the residuals), and
``fit_frf.png`` (the measured H1 frequency response from commanded torque to hub angle and strain at
the multisine lines against the identified model's).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flexsim.identification import Capture, FitResult, measured_frf, model_frf  # noqa: E402

FIGURES = ("fit_time.png", "fit_residuals.png", "fit_frf.png")
UNITS = {"youngs_modulus_pa": "Pa", "hub_inertia_kgm2": "kg m^2", "tip_mass_kg": "kg", "hub_friction_nms": "N m s/rad",
         "coulomb_friction_nm": "N m", "torque_constant_scale": "-"}


def _unit(name: str) -> str:
    if name.startswith("modal_damping") or name.startswith("gauge_gain"):
        return "-"
    if name.startswith("gauge_offset_drift"):
        return "counts/s"
    if name.startswith("gauge_offset"):
        return "counts"
    return UNITS.get(name, "")


def write_figures(out_dir: Path, capture: Capture, result: FitResult) -> list[Path]:
    """The three figures of the report in ``out_dir``; returns their paths."""
    n = capture.samples
    t = np.arange(n) * capture.plan.period_s
    start_s = capture.plan.validation_start * capture.plan.period_s
    channels = [("hub angle [rad]", capture.hub_angle_rad[:n], result.predicted_hub_rad[:n])]
    channels += [(f"gauge {g} [counts]", capture.strain_counts[:n, g], result.predicted_strain_counts[:n, g])
                 for g in range(capture.gauges)]
    paths = []
    for name, residual in (("fit_time.png", False), ("fit_residuals.png", True)):
        fig, axes = plt.subplots(len(channels), 1, figsize=(10, 2.6 * len(channels)), sharex=True, squeeze=False)
        for ax, (label, measured, model) in zip(axes[:, 0], channels):
            if residual:
                ax.plot(t, measured - model, lw=0.5, color="C3")
                ax.set_ylabel(f"residual, {label}")
            else:
                ax.plot(t, measured, lw=0.6, label="measured")
                ax.plot(t, model, lw=0.6, label="model", alpha=0.8)
                ax.set_ylabel(label)
                ax.legend(loc="upper right", fontsize=8)
            ax.axvspan(start_s, t[-1] if len(t) else start_s, color="0.9", zorder=-1)
        axes[-1, 0].set_xlabel("time [s] (shaded: held out for validation)")
        fig.tight_layout()
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        paths.append(out_dir / name)
    freqs, measured = measured_frf(capture)
    model = model_frf(result.beam, capture.gauge_xi, capture.plan.period_s, freqs)
    model[0] *= result.torque_constant_scale
    for g in range(capture.gauges):
        model[1 + g] *= result.torque_constant_scale * result.estimates[f"gauge_gain_{g}"].value * capture.counts_per_strain
    fig, axes = plt.subplots(len(channels), 1, figsize=(8, 2.8 * len(channels)), sharex=True, squeeze=False)
    for ax, (label, *_), m, y in zip(axes[:, 0], channels, model, measured):
        ax.loglog(freqs, np.abs(y), "o", ms=3, label="measured (H1)")
        ax.loglog(freqs, np.abs(m), "-", label="identified model")
        ax.set_ylabel(f"|{label.split(' [')[0]} / torque|")
        ax.legend(fontsize=8)
    for f in result.frequencies:
        for ax in axes[:, 0]:
            ax.axvline(f.value, color="0.6", lw=0.6, ls="--")
    axes[-1, 0].set_xlabel("frequency [Hz]")
    fig.tight_layout()
    fig.savefig(out_dir / "fit_frf.png", dpi=110)
    plt.close(fig)
    paths.append(out_dir / "fit_frf.png")
    return paths


def report_markdown(result: FitResult, capture: Capture, fixed: dict[str, float], context: dict[str, str]) -> str:
    """The report's text: what was held, the estimates, the frequencies, the validation and the figures."""
    lines = ["# flexlink identify", ""]
    lines += [f"- {k}: {v}" for k, v in context.items()]
    lines += ["", "## Held fixed (measured, or not identifiable from torque to angle and strain)", "",
              "| field | value |", "|---|---|"]
    lines += [f"| {k} | {v:.6g} |" for k, v in fixed.items()]
    lines += ["", "One overall scale is not identifiable from torque to angle and strain: scaling every inertia, EI, "
              "the friction and the torque constant together gives the same response. The fixed beam mass "
              "(length, cross-section, density) and a weighed tip mass set it.", "",
              "## Estimates (95 % intervals: Jacobian block-sandwich covariance, residual correlation time "
              f"{result.correlation_time_samples:.0f} samples)", "", "| parameter | value | ± 95 % | unit |", "|---|---|---|---|"]
    for name, e in result.estimates.items():
        note = " (held)" if e.fixed else ""
        lines.append(f"| {name}{note} | {e.value:.6g} | {e.half_width:.3g} | {_unit(name)} |")
    lines += ["", "## Natural frequencies", "", "| mode | f [Hz] | ± 95 % |", "|---|---|---|"]
    lines += [f"| {i + 1} | {f.value:.4f} | {f.half_width:.4f} |" for i, f in enumerate(result.frequencies)]
    lines += ["", "## Validation (NRMSE = RMS error / RMS of the measurement about its mean)", "",
              "| channel | fit part | held-out part |", "|---|---|---|"]
    for name, value in result.nrmse_fit.items():
        held = result.nrmse_validation.get(name)
        lines.append(f"| {name} | {value:.4f} | {'-' if held is None else f'{held:.4f}'} |")
    verdict = "PASSED" if result.passed else "FAILED"
    lines += ["", f"**{verdict}**: {result.reason}. Fit {result.fit_time_s:.1f} s ({result.fit_cpu_s:.1f} s CPU), "
              f"{result.evaluations} evaluations.", "",
              "## Figures", ""]
    lines += [f"![{name}]({name})" for name in FIGURES]
    lines += ["", "`fit_frf.png`: the model's curve is its linear part (no dry friction); below f1 the measured hub "
              "response is lowered by the Coulomb friction the time-domain fit models, and the lightly damped peaks "
              "fall between the multisine lines."]
    return "\n".join(lines) + "\n"
