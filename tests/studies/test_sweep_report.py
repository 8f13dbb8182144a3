"""Sweep maps and Markdown: cells aggregate the right points; files are written."""

from __future__ import annotations

import numpy as np

from hil.studies.sweep_report import map_grid, markdown, plot_maps


def _rows():
    rows = []
    for i, (length, q, s, seed) in enumerate([(0.4, 0.5, 0.1, 0), (0.4, 0.5, 0.1, 1), (0.4, 1.0, 0.1, 0),
                                              (0.8, 0.5, 0.2, 0)]):
        converged = seed == 0
        rows.append({"index": i, "length_m": length, "q": q, "s": s, "r": 1.0, "learning_rate": 0.1, "seed": seed,
                     "converged": converged, "overshoot_pct": 2.0 * (i + 1), "settling_time_s": 1.0 + i,
                     "fixed_point_radius": 0.99})
    return rows


def test_a_cell_is_the_fraction_converged_and_medians_of_the_converged():
    xs, ys, cells = map_grid(_rows(), "q", "s", 0.4, "converged")
    assert xs == [0.5, 1.0] and ys == [0.1]
    np.testing.assert_array_equal(cells, [[0.5, 1.0]])
    _, _, settling = map_grid(_rows(), "q", "s", 0.4, "settling_time_s")
    np.testing.assert_array_equal(settling, [[1.0, 3.0]])


def test_maps_and_markdown(tmp_path):
    maps = plot_maps(_rows(), "q", "s", tmp_path)
    assert [p.name for p in maps] == ["map_converged.png", "map_overshoot_pct.png", "map_settling_time_s.png"]
    assert all(p.stat().st_size > 1000 for p in maps)
    summary = {"configurations": 4, "wall_s": 1.0, "configs_per_s": 4.0, "workers": 0,
               "verdicts": {"converged": 3, "not converged": 1}, "best": [_rows()[0]]}
    text = markdown(_rows(), summary, "q", "s", maps)
    assert "| 0.4 | 3 | 2 | 0.9900 |" in text and "![map_converged](map_converged.png)" in text
