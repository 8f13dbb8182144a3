"""Run plots: the drawn lines are the trajectories' columns; the PNG files are readable images."""

import matplotlib.image
import matplotlib.pyplot as plt
import pytest

from hil.core.plots import plot_run, plot_runs, run_figure
from hil.core.settings import SimSettings
from hil.studies.simulate import simulate


@pytest.fixture(scope="module")
def runs():
    settings = {"reference": "square:0.5:2", "duration_s": 1.0}
    return {kind: simulate(SimSettings(controller=kind, **settings)).trajectory for kind in ("float", "fixed")}


def _lines(ax):
    return {line.get_label(): line for line in ax.get_lines()}


def test_overlay_draws_reference_tip_hub_and_torque_of_each_run(runs):
    fig = run_figure(runs, "float vs fixed")
    angles, torque = fig.axes
    lines = _lines(angles)
    assert set(lines) == {"reference", "float tip", "float hub", "fixed tip", "fixed hub"}
    assert list(lines["reference"].get_ydata()) == runs["float"].reference_rad
    for label, trajectory in runs.items():
        assert list(lines[f"{label} tip"].get_xdata()) == trajectory.time_s
        assert list(lines[f"{label} tip"].get_ydata()) == trajectory.tip_rad
        assert list(lines[f"{label} hub"].get_ydata()) == trajectory.hub_rad
        assert list(_lines(torque)[f"{label} torque"].get_ydata()) == trajectory.applied_torque_nm
    assert angles.get_title() == "float vs fixed"
    plt.close(fig)


def test_png_files_are_readable_images(runs, tmp_path):
    single = plot_run(runs["fixed"], tmp_path / "one.png", "fixed")
    overlay = plot_runs(runs, tmp_path / "two.png", "both")
    for path in (single, overlay):
        image = matplotlib.image.imread(path)
        assert image.ndim == 3 and image.shape[0] >= 400 and image.shape[1] >= 600


def test_no_trajectory_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="trajectories"):
        plot_runs({}, tmp_path / "x.png", "empty")
