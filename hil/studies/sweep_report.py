"""What a sweep's rows show: converged / overshoot / settling maps over two axes, one panel per length,
and a Markdown summary.

Each map cell aggregates the points that share its two axis values and its length (over every other
axis, e.g. seeds): ``converged`` is the fraction converged, ``overshoot`` and ``settling`` the median
of the converged points' last-step overshoot [%] and 2 % settling time [s] (blank where none
converged).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

MAPS = {"converged": "fraction converged", "overshoot_pct": "median overshoot of converged [%]",
        "settling_time_s": "median settling of converged [s]"}


def read_rows(path: Path) -> list[dict[str, Any]]:
    """Every row of a sweep's ``results.parquet``."""
    return pq.read_table(path).to_pylist()


def map_grid(rows: Sequence[dict[str, Any]], x: str, y: str, length_m: float,
             figure: str) -> tuple[list[Any], list[Any], np.ndarray]:
    """(x values, y values, cells[y, x]) of one panel: the points at ``length_m`` aggregated by ``figure``."""
    here = [r for r in rows if r["length_m"] == length_m]
    xs, ys = sorted({r[x] for r in here}), sorted({r[y] for r in here})
    cells = np.full((len(ys), len(xs)), np.nan)
    for j, yv in enumerate(ys):
        for i, xv in enumerate(xs):
            cell = [r for r in here if r[x] == xv and r[y] == yv]
            if figure == "converged":
                cells[j, i] = np.mean([bool(r["converged"]) for r in cell]) if cell else np.nan
            else:
                values = [r[figure] for r in cell if r["converged"] and r[figure] is not None]
                cells[j, i] = np.median(values) if values else np.nan
    return xs, ys, cells


def plot_maps(rows: Sequence[dict[str, Any]], x: str, y: str, out_dir: Path) -> list[Path]:
    """``map_converged.png``, ``map_overshoot_pct.png``, ``map_settling_time_s.png`` in ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lengths = sorted({r["length_m"] for r in rows})
    written = []
    for figure, label in MAPS.items():
        fig, axes = plt.subplots(1, len(lengths), figsize=(3.2 * len(lengths) + 1.0, 3.2), squeeze=False)
        for ax, length in zip(axes[0], lengths):
            xs, ys, cells = map_grid(rows, x, y, length, figure)
            image = ax.imshow(cells, origin="lower", aspect="auto", cmap="viridis",
                              vmin=0.0 if figure == "converged" else None, vmax=1.0 if figure == "converged" else None)
            ax.set_xticks(range(len(xs)), [f"{v:g}" if isinstance(v, float) else str(v) for v in xs], fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{v:g}" if isinstance(v, float) else str(v) for v in ys], fontsize=7)
            ax.set_xlabel(x)
            ax.set_title(f"L = {length:g} m", fontsize=9)
            for (j, i), value in np.ndenumerate(cells):
                if np.isfinite(value):
                    ax.text(i, j, f"{value:.2g}", ha="center", va="center", fontsize=6, color="white")
            fig.colorbar(image, ax=ax, fraction=0.046)
        axes[0][0].set_ylabel(y)
        fig.suptitle(label, fontsize=10)
        fig.tight_layout()
        path = out_dir / f"map_{figure}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def markdown(rows: Sequence[dict[str, Any]], summary: dict[str, Any], x: str, y: str, maps: Sequence[Path],
             verified: Sequence[dict[str, Any]] = ()) -> str:
    """The sweep's Markdown summary: counts, converged per length, the best points, fixed-point checks, maps."""
    lines = ["# Sweep summary", "",
             f"{summary['configurations']} configurations in {summary['wall_s']:.1f} s "
             f"({summary['configs_per_s']:.1f} per second, {summary['workers']} workers); "
             + ", ".join(f"{n} {v}" for v, n in sorted(summary["verdicts"].items())) + ".", "",
             "| L [m] | points | converged | median fixed-point radius |", "|---|---|---|---|"]
    for length in sorted({r["length_m"] for r in rows}):
        here = [r for r in rows if r["length_m"] == length]
        radius = np.median([r["fixed_point_radius"] for r in here])
        lines.append(f"| {length:g} | {len(here)} | {sum(bool(r['converged']) for r in here)} | {radius:.4f} |")
    best = summary.get("best", [])
    if best:
        lines += ["", "Best converged points (shortest settling, then overshoot):", "",
                  "| index | L [m] | q | r | s | learning rate | seed | settling [s] | overshoot [%] |",
                  "|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {b['index']} | {b['length_m']:g} | {b['q']:.4g} | {b['r']:.4g} | {b['s']:.4g} | "
                  f"{b['learning_rate']:.4g} | {b['seed']} | {b['settling_time_s']:.3f} | {b['overshoot_pct']:.2f} |"
                  for b in best]
    if verified:
        lines += ["", "Rerun with the fixed-point controller (`--verify-fixed`):", "",
                  "| index | float verdict | fixed verdict | fixed settling [s] | fixed overshoot [%] |",
                  "|---|---|---|---|---|"]
        lines += [f"| {v['index']} | {v['float_verdict']} | {v['verdict']} | "
                  f"{'—' if v['settling_time_s'] is None else format(v['settling_time_s'], '.3f')} | "
                  f"{v['overshoot_pct']:.2f} |" for v in verified]
    if maps:
        lines += ["", f"Maps over {x} × {y}, one panel per length:", ""]
        lines += [f"![{p.stem}]({p.name})" for p in maps]
    return "\n".join(lines) + "\n"
