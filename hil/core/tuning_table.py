"""The tuned settings shipped with the package: one entry per beam length (``flexlink tune`` writes them).

``hil/core/tuned/tuned.json`` holds, per length: the number of strain gauges, the
``ControllerConfig`` fields the tuner chose (cost weights, tip blend, estimator, learning rate),
the fixed-point law's margins, and optionally the file name (in the same directory) of
weights learned offline for that length. ``flexlink sim``, ``flexlink hil run`` and
``flexlink export-c --length-m L`` start from the entry of the **nearest shipped length**
(ties: the shorter); explicit options override any of its fields.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.core.plant import PlantConfig

GAUGE_POSITIONS = {1: (0.05,), 2: (0.05, 0.55)}
"""Strain-gauge positions (fractions of the length) per number of gauges, as the tuner places them."""
TUNED_DIR = Path(__file__).with_name("tuned")
TUNED_PATH = TUNED_DIR / "tuned.json"


@dataclass(frozen=True)
class TunedEntry:
    """One shipped length: length_m, gauges, controller_settings (ControllerConfig fields),
    weights_path (offline-learned weights, None when none are shipped), analysis (the tuner's
    figures, informational)."""

    length_m: float
    gauges: int
    controller_settings: dict[str, Any]
    weights_path: str | None = None
    analysis: dict[str, Any] = field(default_factory=dict)

    @property
    def gauge_xi(self) -> tuple[float, ...]:
        """The gauge positions of this entry (``GAUGE_POSITIONS``)."""
        return GAUGE_POSITIONS[self.gauges]


def load_table(path: Path = TUNED_PATH) -> list[TunedEntry]:
    """Every entry of the table at ``path`` (empty when the file does not exist), sorted by length."""
    if not path.is_file():
        return []
    entries = []
    for row in json.loads(path.read_text())["lengths"]:
        weights = row.get("weights")
        entries.append(TunedEntry(
            length_m=float(row["length_m"]),
            gauges=int(row["gauges"]),
            controller_settings=dict(row["controller_settings"]),
            weights_path=None if weights is None else str(path.parent / weights),
            analysis=dict(row.get("analysis", {})),
        ))
    return sorted(entries, key=lambda e: e.length_m)


def tuned_entry(length_m: float, path: Path = TUNED_PATH) -> TunedEntry | None:
    """The entry of the shipped length nearest to ``length_m`` [m] (ties: the shorter); None if none is shipped."""
    entries = load_table(path)
    if not entries:
        return None
    return min(entries, key=lambda e: (abs(e.length_m - length_m), e.length_m))


def write_entry(entry: dict[str, Any], path: Path = TUNED_PATH) -> Path:
    """Insert or replace the row for ``entry['length_m']`` in the table at ``path`` (created); returns the path."""
    rows = json.loads(path.read_text())["lengths"] if path.is_file() else []
    rows = [r for r in rows if abs(float(r["length_m"]) - float(entry["length_m"])) > 1e-9] + [entry]
    rows.sort(key=lambda r: float(r["length_m"]))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"lengths": rows}, indent=1) + "\n")
    return path


def with_tuned(plant: PlantConfig, controller_settings: dict[str, Any], gauges: int | None = None,
               path: Path = TUNED_PATH) -> tuple[PlantConfig, dict[str, Any], TunedEntry | None]:
    """``plant`` and ``controller_settings`` on top of the nearest shipped entry for the beam's length.

    The entry's settings are the base and ``controller_settings`` override them; the plant gets the
    entry's gauge positions unless ``gauges`` (a ``GAUGE_POSITIONS`` count) is given. Without a
    shipped entry nothing changes (``gauges`` still places the gauges).
    """
    if gauges is not None and gauges not in GAUGE_POSITIONS:
        raise ValueError(f"gauges = {gauges!r} is not allowed; choose one of {', '.join(map(str, GAUGE_POSITIONS))}")
    entry = tuned_entry(plant.beam.length_m, path)
    count = gauges if gauges is not None else (entry.gauges if entry is not None else None)
    if count is not None:
        plant = dataclasses.replace(plant, gauge_xi=GAUGE_POSITIONS[count])
    base = {} if entry is None else entry.controller_settings
    return plant, base | dict(controller_settings), entry
