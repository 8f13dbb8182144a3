"""PNG figures of the plant analysis (paper Figs. 1, 2-3 and 9), drawn with matplotlib's Agg backend."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from flexsim.analysis import frequencies_vs_length, poles, tip_zeros  # noqa: E402
from flexsim.gauge import gauge_prediction  # noqa: E402
from flexsim.model import Fidelity, build_model  # noqa: E402
from flexsim.modes import Basis  # noqa: E402
from flexsim.params import BeamParams  # noqa: E402

FIG1_LENGTHS_M = np.linspace(0.2, 2.0, 91)
PAPER_POLE_ZERO_LENGTHS_M = (0.8, 1.4)


def _finish(fig: plt.Figure, ax: plt.Axes, path: Path, which: str = "major") -> Path:
    """Grid, legend, tight layout; save ``fig`` as a PNG at ``path`` and close it."""
    ax.grid(True, which=which, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_frequencies(params: BeamParams, path: Path) -> Path:
    """Fig. 1: the first four natural frequencies [Hz] against beam length 0.2-2 m."""
    freqs = frequencies_vs_length(FIG1_LENGTHS_M, params, 4)
    fig, ax = plt.subplots(figsize=(6, 4))
    for i in range(freqs.shape[1]):
        ax.semilogy(FIG1_LENGTHS_M, freqs[:, i], label=f"f{i + 1}")
    ax.set_xlabel("beam length [m]")
    ax.set_ylabel("natural frequency [Hz]")
    ax.set_title("Natural frequency vs beam length (Fig. 1)")
    return _finish(fig, ax, path, which="both")


def plot_pole_zero(params: BeamParams, fidelity: Fidelity, basis: Basis, path: Path) -> Path:
    """Figs. 2-3: poles (x) and torque -> tip zeros (o) in the s-plane at ``params.length_m``."""
    model = build_model(params, fidelity, basis)
    p, z = poles(model.ss), tip_zeros(model)
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(p.real, p.imag, "x", markersize=9, label="poles")
    ax.plot(z.real, z.imag, "o", fillstyle="none", markersize=9, label="tip zeros")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.axvline(0.0, color="k", lw=0.5)
    ax.set_xlabel("real [1/s]")
    ax.set_ylabel("imaginary [rad/s]")
    ax.set_title(f"Tip pole-zero map, L = {params.length_m:g} m ({fidelity}, {params.n_modes} modes)")
    return _finish(fig, ax, path)


def plot_gauge_prediction(params: BeamParams, fidelity: Fidelity, path: Path) -> Path:
    """Fig. 9 at ``params.length_m``: true and single-gauge predicted tip angle [rad] after a +/- torque pulse."""
    prediction = gauge_prediction(params, fidelity=fidelity)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(prediction.time_s, prediction.tip_true_rad, label="model tip")
    ax.plot(prediction.time_s, prediction.tip_predicted_rad, "--", label="predicted tip (1 gauge)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tip angle [rad]")
    ax.set_title(f"Gauge tip prediction, L = {params.length_m:g} m, RMS error {prediction.rms_error_rad:.3g} rad (Fig. 9)")
    return _finish(fig, ax, path)


def write_analysis_plots(params: BeamParams, fidelity: Fidelity, basis: Basis, directory: Path) -> list[Path]:
    """Write Fig. 1, the pole-zero maps at ``params.length_m``, 0.8 m and 1.4 m, and Fig. 9 at ``params.length_m``
    into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    written = [plot_frequencies(params, directory / "fig1_frequencies.png")]
    lengths = sorted({params.length_m, *PAPER_POLE_ZERO_LENGTHS_M})
    for length in lengths:
        written.append(plot_pole_zero(params.with_length(length), fidelity, basis, directory / f"pole_zero_{length:g}m.png"))
    written.append(plot_gauge_prediction(params, fidelity, directory / "fig9_gauge_prediction.png"))
    return written
