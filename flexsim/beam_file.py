"""A beam file: one ``BeamParams`` as TOML, its field names as the top-level keys (SI units).

::

    # my arm: 0.6 m aluminium strip, geared hub
    length_m = 0.6
    width_m = 0.001
    height_m = 0.02
    tip_mass_kg = 0.05
    hub_inertia_kgm2 = 0.002
    gear_ratio = 10.0
    rotor_inertia_kgm2 = 8e-5
    coulomb_friction_nm = 0.02
    static_friction_nm = 0.03
    modal_damping = 0.005          # or one ratio per mode: [0.005, 0.01]

A key left out takes the ``BeamParams`` default. ``load_beam`` refuses an unknown key (naming
the known ones), a value of the wrong type, and a value out of range (naming the file, the key
and the allowed range, from ``BeamParams``' own checks). A HIL scenario's ``[beam]`` table is
the same thing (``beam_from_table``). ``dump_beam`` writes every field, so a file read back
gives an equal ``BeamParams``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

from flexsim.params import BeamParams

BEAM_FIELDS = tuple(f.name for f in dataclasses.fields(BeamParams))
"""The keys of a beam file, in ``BeamParams`` order."""


def load_beam(path: str | Path) -> BeamParams:
    """The ``BeamParams`` of the beam file at ``path``; ``ValueError`` naming the file and what is wrong."""
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text())
    except OSError as err:
        raise ValueError(f"beam file {str(path)!r}: {err.strerror or err}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"beam file {str(path)!r}: not TOML: {err}") from None
    return beam_from_table(table, f"beam file {str(path)!r}")


def beam_from_table(table: dict[str, Any], where: str) -> BeamParams:
    """The ``BeamParams`` of a table of its fields (a beam file, a scenario's ``[beam]``); ``ValueError``
    starting with ``where`` for an unknown key, a wrong type or a value out of range."""
    if not isinstance(table, dict):
        raise ValueError(f"{where} = {table!r} must be a table of BeamParams fields")
    unknown = sorted(set(table) - set(BEAM_FIELDS))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(BEAM_FIELDS)}")
    values = {key: _value(where, key, value) for key, value in table.items()}
    try:
        return BeamParams(**values)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def _value(where: str, key: str, value: Any) -> Any:
    """``value`` as the field needs it (a list of damping ratios as a tuple); ``ValueError`` for a wrong type."""
    if key == "n_modes":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: n_modes = {value!r} has the wrong type; it must be an integer")
        return value
    if key == "modal_damping" and isinstance(value, list):
        if not all(_is_number(v) for v in value):
            raise ValueError(f"{where}: modal_damping = {value!r} has the wrong type; it must be a number or a "
                             "list of numbers")
        return tuple(float(v) for v in value)
    if not _is_number(value):
        raise ValueError(f"{where}: {key} = {value!r} has the wrong type; it must be a number")
    return float(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def beam_table(beam: BeamParams) -> dict[str, Any]:
    """Every field of ``beam`` as a plain table (the inverse of ``beam_from_table``; tuples as lists)."""
    return {name: list(v) if isinstance(v := getattr(beam, name), tuple) else v for name in BEAM_FIELDS}


def toml_value(value: Any) -> str:
    """One TOML value: a bool, int, float (round-trips exactly), string or list of those."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{value!r} has no TOML form here; only finite numbers are written")
        return repr(float(value))
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise ValueError(f"{value!r} ({type(value).__name__}) has no TOML form here")


def toml_lines(table: dict[str, Any]) -> list[str]:
    """``key = value`` lines of a flat table (``toml_value``)."""
    return [f"{key} = {toml_value(value)}" for key, value in table.items()]


def dump_beam(beam: BeamParams, path: str | Path, comment: str = "") -> Path:
    """Write ``beam`` as a beam file (every field; ``comment`` as a leading ``#`` line); returns the path."""
    path = Path(path)
    header = [f"# {line}" for line in comment.splitlines()]
    path.write_text("\n".join([*header, *toml_lines(beam_table(beam))]) + "\n")
    return path
