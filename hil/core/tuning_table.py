"""The tuned settings shipped with the package: one entry per length of the built-in beam (``flexlink tune --ship``).

``hil/core/tuned/tuned.json`` holds, per length: the number of strain gauges, the
``ControllerConfig`` fields the tuner chose (cost weights, tip blend, estimator, learning rate),
the fixed-point law's margins, and optionally the file name (in the same directory) of
weights learned offline for that length.

An entry serves a length only when it matches it within ``LENGTH_TOLERANCE_M`` — there is no
nearest-length rule. ``shipped_entry(beam)`` is the entry of a beam: the built-in beam
(``BeamParams`` defaults, but for the length and the model's modes, modal damping and viscous
hub friction) at a shipped length; any other beam has none. ``flexlink sim``, ``hil run``,
``export-c``, ``controller`` and ``deploy`` start from it; for a beam without one they tune on
the spot (``hil.cli._tuning``), and ``--settings FILE`` (``hil.core.settings_file``) replaces the
table altogether. ``with_tuned`` (scenarios with ``tuned = true``, sweeps) raises for a length
without an entry. Explicit options override any of an entry's fields.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexsim.params import BeamParams
from hil.core.plant import PlantConfig

GAUGE_POSITIONS = {1: (0.05,), 2: (0.05, 0.55)}
"""Strain-gauge positions (fractions of the length) per number of gauges, as the tuner places them."""
TUNED_DIR = Path(__file__).with_name("tuned")
TUNED_PATH = TUNED_DIR / "tuned.json"
LENGTH_TOLERANCE_M = 1e-3
"""An entry serves a length within this distance of its own [m]."""
MODEL_FIELDS = ("length_m", "n_modes", "modal_damping", "hub_friction_nms")
"""``BeamParams`` fields a beam may set and still be the built-in beam of the table (the length picks the entry;
the others are choices of the model a run simulates)."""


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
    """The entry of the shipped length within ``LENGTH_TOLERANCE_M`` of ``length_m`` [m]; None if none is shipped."""
    matches = [e for e in load_table(path) if abs(e.length_m - length_m) <= LENGTH_TOLERANCE_M]
    return min(matches, key=lambda e: abs(e.length_m - length_m), default=None)


def is_builtin_beam(beam: BeamParams) -> bool:
    """True when ``beam`` is the built-in beam in every field but ``MODEL_FIELDS``."""
    builtin = dataclasses.replace(BeamParams(), **{name: getattr(beam, name) for name in MODEL_FIELDS})
    return beam == builtin


def shipped_entry(beam: BeamParams, path: Path = TUNED_PATH) -> TunedEntry | None:
    """The shipped entry of ``beam``: the built-in beam (``is_builtin_beam``) at a shipped length; else None."""
    return tuned_entry(beam.length_m, path) if is_builtin_beam(beam) else None


def shipped_lengths_m(path: Path = TUNED_PATH) -> tuple[float, ...]:
    """The lengths [m] the table at ``path`` has entries for."""
    return tuple(e.length_m for e in load_table(path))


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
    """``plant`` and ``controller_settings`` on top of the shipped entry for the beam's length (``tuned_entry``).

    The entry's settings are the base and ``controller_settings`` override them; the plant gets the
    entry's gauge positions unless ``gauges`` (a ``GAUGE_POSITIONS`` count) is given. A length
    without a shipped entry is a ``ValueError`` naming the shipped lengths and the way out.
    """
    if gauges is not None and gauges not in GAUGE_POSITIONS:
        raise ValueError(f"gauges = {gauges!r} is not allowed; choose one of {', '.join(map(str, GAUGE_POSITIONS))}")
    length_m = plant.beam.length_m
    entry = tuned_entry(length_m, path)
    if entry is None:
        shipped = ", ".join(f"{x:g}" for x in shipped_lengths_m(path)) or "none"
        raise ValueError(f"no shipped tuned settings for length_m = {length_m:g} m (shipped, within "
                         f"{LENGTH_TOLERANCE_M * 1e3:g} mm: {shipped}); tune it (`flexlink tune --length-m "
                         f"{length_m:g} --out DIR`, then --settings DIR/settings.toml) or run untuned")
    plant = dataclasses.replace(plant, gauge_xi=GAUGE_POSITIONS[gauges if gauges is not None else entry.gauges])
    return plant, entry.controller_settings | dict(controller_settings), entry
