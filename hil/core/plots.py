"""PNG figures of closed-loop runs in the style of the paper's Figs. 5-8 (matplotlib Agg).

Top panel: tip angle (solid) and hub angle (dashed) of each run with the reference; bottom
panel: the applied torque. ``plot_runs`` overlays several runs (e.g. float vs fixed ANN).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from hil.core.trajectory import Trajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


@cache
def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the Agg backend, imported on first use: what imports this module without
    drawing (a HIL node, the orchestrator until its run is done) does not pay matplotlib's import."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  (the backend must be chosen first)

    return plt


def plot_run(trajectory: Trajectory, path: str | Path, title: str) -> Path:
    """One run: tip and hub angle with the reference [rad], and torque [N*m], vs time [s]."""
    return plot_runs({"": trajectory}, path, title)


def plot_runs(trajectories: Mapping[str, Trajectory], path: str | Path, title: str) -> Path:
    """Overlay runs keyed by label (the reference is drawn from the first); writes ``path``."""
    fig = run_figure(trajectories, title)
    path = Path(path)
    fig.savefig(path, dpi=120)
    pyplot().close(fig)
    return path


def run_figure(trajectories: Mapping[str, Trajectory], title: str) -> Figure:
    """The figure of ``plot_runs``: axes[0] angles [rad], axes[1] torque [N*m], vs time [s]."""
    if not trajectories:
        raise ValueError("plot_runs: trajectories is empty; give at least one labelled trajectory")
    fig, (angles, torque) = pyplot().subplots(2, 1, sharex=True, figsize=(8, 6), height_ratios=(2, 1))
    first = next(iter(trajectories.values()))
    angles.plot(first.time_s, first.reference_rad, color="k", lw=1.0, label="reference")
    for index, (label, trajectory) in enumerate(trajectories.items()):
        _plot_one(angles, torque, trajectory, label, f"C{index}")
    _finish(angles, torque, title)
    fig.tight_layout()
    return fig


def _plot_one(angles: Axes, torque: Axes, trajectory: Trajectory, label: str, color: str) -> None:
    prefix = f"{label} " if label else ""
    angles.plot(trajectory.time_s, trajectory.tip_rad, color=color, lw=1.2, label=f"{prefix}tip")
    angles.plot(trajectory.time_s, trajectory.hub_rad, color=color, lw=0.8, ls="--", label=f"{prefix}hub")
    torque.plot(trajectory.time_s, trajectory.applied_torque_nm, color=color, lw=0.8, label=f"{prefix}torque")


def _finish(angles: Axes, torque: Axes, title: str) -> None:
    angles.set_title(title)
    angles.set_ylabel("angle [rad]")
    angles.legend(loc="best", fontsize="small")
    angles.grid(True, alpha=0.3)
    torque.set_xlabel("time [s]")
    torque.set_ylabel("torque [N*m]")
    torque.grid(True, alpha=0.3)
