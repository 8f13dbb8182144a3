"""A settings file: the controller settings for one beam, as ``flexlink tune --out DIR`` writes them.

``DIR/settings.toml`` (TOML; every verb that runs a controller takes it as ``--settings FILE``)::

    torque_limit_nm = 2.0        # the actuator's torque limit [N*m] (PlantConfig / ControllerConfig)
    gear_ratio = 1.0             # motor revolutions per hub revolution (the beam's BeamParams.gear_ratio)
    gauge_xi = [0.05]            # strain-gauge positions, fractions of the length (1..4 gauges)
    weights = "weights.npz"      # optional: initial network weights (Weights.save), beside this file
    [controller]                 # ControllerConfig fields (those the tuner chose; weight_seed draws the
    cost = "extended"            #   initial weights when no weights file is named)
    q = 0.2
    weight_seed = 0
    [beam]                       # the beam it was tuned for: a beam file's keys without gear_ratio
    length_m = 0.6
    n_modes = 4
    [friction_compensation]      # optional: the hub-friction feed-forward (FrictionCompensation fields;
    enabled = true               #   docs/controller.md "Friction compensation"), off without the table
    coulomb_nm = 0.06
    static_nm = 0.078
    stribeck_velocity_rad_s = 0.05
    velocity_deadband_rad_s = 0.02
    error_deadband_rad = 0.01
    [margins]                    # the tuner's figures (settling time [s], worst |z|, ...): information only

The same file means the same thing in every verb: the plant is ``plant_config()`` (the beam, the
gauges, the torque limit) and the controller's configuration ``controller_config_for(plant,
**controller_settings)`` — the plant-derived fields (period, tip gains per count, offsets, input
scales) from the model, unless ``[controller]`` names them. ``load_settings`` refuses unknown keys
(listing the known ones) and names the file, the field and the allowed range of a bad value.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_model.config import ControllerConfig, FixedFormats, FrictionCompensation
from flexsim.beam_file import beam_from_table, beam_table, toml_lines
from flexsim.params import BeamParams
from hil.core.configure import controller_config_for
from hil.core.plant import Plant, PlantConfig
from hil.core.typecheck import check_types

SETTINGS_NAME = "settings.toml"
"""The file ``flexlink tune --out DIR`` writes in DIR."""
FRICTION_TABLE = "friction_compensation"
"""The top-level table of the friction feed-forward (``ControllerConfig.friction_compensation``)."""
TOP_LEVEL_KEYS = ("torque_limit_nm", "gear_ratio", "gauge_xi", "weights", "controller", "beam", FRICTION_TABLE, "margins")
CONTROLLER_KEYS = tuple(f.name for f in dataclasses.fields(ControllerConfig) if f.name not in ("torque_limit_nm", FRICTION_TABLE))
"""``[controller]`` keys: every ``ControllerConfig`` field but ``torque_limit_nm`` and ``friction_compensation``
(top-level)."""
FRICTION_KEYS = tuple(f.name for f in dataclasses.fields(FrictionCompensation))
"""``[friction_compensation]`` keys: the ``FrictionCompensation`` fields."""
MAX_GAUGES = 4
TORQUE_LIMIT_RANGE_NM = (1e-4, 1e3)
"""Allowed ``torque_limit_nm`` [N*m] (``ControllerConfig.torque_limit_nm``'s range)."""


@dataclass(frozen=True)
class ControllerSettings:
    """One settings file: beam, gauge positions, torque limit [N*m], ``ControllerConfig`` fields, weights.

    controller: ``ControllerConfig`` fields as plain values (``formats`` a table of ``FixedFormats``
    fields, ``friction_compensation`` one of ``FrictionCompensation`` fields: the file's ``[friction_compensation]``). weights_path: initial weights (``.npz``), None: drawn from ``weight_seed``. margins: the
    tuner's figures, informational (never read back into a run).
    """

    beam: BeamParams
    controller: dict[str, Any]
    gauge_xi: tuple[float, ...] = (0.05,)
    torque_limit_nm: float = PlantConfig.torque_limit_nm
    weights_path: str | None = None
    margins: dict[str, Any] = field(default_factory=dict)

    @property
    def gear_ratio(self) -> float:
        """Motor revolutions per hub revolution (the beam's)."""
        return self.beam.gear_ratio

    def plant_config(self, **fields: Any) -> PlantConfig:
        """The plant of these settings; ``fields`` set other ``PlantConfig`` fields (fidelity, seed, ...) or override
        these (an explicit ``torque_limit_nm``)."""
        own = {"beam": self.beam, "gauge_xi": self.gauge_xi, "torque_limit_nm": self.torque_limit_nm}
        return PlantConfig(**(own | fields))

    def controller_settings(self) -> dict[str, Any]:
        """``controller`` as ``ControllerConfig`` keyword arguments (lists as tuples, ``formats`` built)."""
        return controller_settings_of(self.controller)

    def controller_config(self) -> ControllerConfig:
        """The ``ControllerConfig`` every verb builds from these settings (on ``plant_config()``)."""
        return controller_config_for(Plant(self.plant_config()), **self.controller_settings())


def friction_compensation_of(beam: BeamParams) -> dict[str, Any] | None:
    """The ``[friction_compensation]`` table that cancels ``beam``'s dry hub friction (its Coulomb, static and
    Stribeck fields, on; the default deadbands), None for a beam without dry friction."""
    if not beam.has_dry_friction:
        return None
    return {"enabled": True, "coulomb_nm": beam.coulomb_friction_nm, "static_nm": beam.static_friction_nm,
            "stribeck_velocity_rad_s": beam.stribeck_velocity_rad_s}


def controller_settings_of(table: dict[str, Any]) -> dict[str, Any]:
    """A table of ``ControllerConfig`` fields as keyword arguments: lists as tuples, a ``formats`` table as
    ``FixedFormats``, a ``friction_compensation`` table as ``FrictionCompensation``."""
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    if isinstance(values.get("formats"), dict):
        values["formats"] = FixedFormats(**values["formats"])
    if isinstance(values.get(FRICTION_TABLE), dict):
        values[FRICTION_TABLE] = FrictionCompensation(**values[FRICTION_TABLE])
    return values


def load_settings(path: str | Path) -> ControllerSettings:
    """The settings file at ``path``, checked (``ValueError`` naming the file, the field and the allowed range)."""
    path = Path(path)
    where = f"settings file {str(path)!r}"
    try:
        data = tomllib.loads(path.read_text())
    except OSError as err:
        raise ValueError(f"{where}: {err.strerror or err}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{where}: not TOML: {err}") from None
    settings = settings_from_table(data, where, path.parent)
    try:
        settings.controller_config()
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    return settings


def settings_from_table(data: dict[str, Any], where: str, directory: Path) -> ControllerSettings:
    """The settings of a parsed settings file (``weights`` relative to ``directory``); ``ValueError`` starting with
    ``where`` for a bad key or value."""
    _check_keys(where, data, TOP_LEVEL_KEYS)
    for table in ("controller", "beam", FRICTION_TABLE, "margins"):
        if not isinstance(data.get(table, {}), dict):
            raise ValueError(f"{where}: {table} = {data[table]!r} must be a table ([{table}] in TOML)")
    controller = dict(data.get("controller", {}))
    _check_keys(f"{where} [controller]", controller, CONTROLLER_KEYS)
    check_types(f"{where} [controller]", ControllerConfig, controller)
    if FRICTION_TABLE in data:
        controller[FRICTION_TABLE] = _friction(f"{where} [{FRICTION_TABLE}]", dict(data[FRICTION_TABLE]))
    beam = dict(data.get("beam", {}))
    if "gear_ratio" in beam:
        raise ValueError(f"{where} [beam]: gear_ratio is a top-level key of a settings file, not a [beam] key")
    if "gear_ratio" in data:
        beam["gear_ratio"] = data["gear_ratio"]
    torque_limit_nm = data.get("torque_limit_nm", PlantConfig.torque_limit_nm)
    _check_number(where, "torque_limit_nm", torque_limit_nm, *TORQUE_LIMIT_RANGE_NM)
    gauge_xi = _gauge_xi(where, data.get("gauge_xi", list(PlantConfig.gauge_xi)))
    gains = controller.get("tip_gain_rad_per_count")
    if gains is not None and len(gains) != len(gauge_xi):
        raise ValueError(f"{where}: [controller] tip_gain_rad_per_count has {len(gains)} entries; must equal the "
                         f"number of gauges in gauge_xi ({len(gauge_xi)})")
    return ControllerSettings(
        beam=beam_from_table(beam, f"{where} [beam]"), controller=controller, gauge_xi=gauge_xi,
        torque_limit_nm=float(torque_limit_nm), weights_path=_weights(where, data.get("weights"), directory),
        margins=dict(data.get("margins", {})),
    )


def _friction(where: str, table: dict[str, Any]) -> dict[str, Any]:
    """The ``[friction_compensation]`` table, checked (keys, types, ranges: ``ValueError`` starting with ``where``)."""
    _check_keys(where, table, FRICTION_KEYS)
    check_types(where, FrictionCompensation, table)
    try:
        FrictionCompensation(**table)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    return table


def _check_keys(where: str, table: dict[str, Any], known: tuple[str, ...]) -> None:
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")


def _check_number(where: str, name: str, value: Any, low: float, high: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}: {name} = {value!r} is not a finite number; allowed {low:g} <= {name} <= {high:g}")
    if not low <= value <= high:
        raise ValueError(f"{where}: {name} = {value!r} is out of range; allowed {low:g} <= {name} <= {high:g}")


def _gauge_xi(where: str, value: Any) -> tuple[float, ...]:
    """1..``MAX_GAUGES`` gauge positions, each a fraction 0 < xi < 1 of the length."""
    if not isinstance(value, list) or not 1 <= len(value) <= MAX_GAUGES:
        raise ValueError(f"{where}: gauge_xi = {value!r} must be a list of 1..{MAX_GAUGES} positions (fractions of "
                         "the length)")
    for xi in value:
        if isinstance(xi, bool) or not isinstance(xi, (int, float)) or not 0.0 < xi < 1.0:
            raise ValueError(f"{where}: gauge_xi entry {xi!r} is out of range; allowed 0 < gauge_xi[i] < 1")
    return tuple(float(xi) for xi in value)


def _weights(where: str, value: Any, directory: Path) -> str | None:
    """The weights file named by ``weights`` (relative to ``directory``), which must exist; None without one."""
    if value is None:
        return None
    if not isinstance(value, str):
        raise ValueError(f"{where}: weights = {value!r} must be a string (a .npz file beside the settings file)")
    path = directory / value
    if not path.is_file():
        raise ValueError(f"{where}: weights = {value!r}: no such file {str(path)!r}")
    return str(path)


def dump_settings(settings: ControllerSettings, path: str | Path, comment: str = "") -> Path:
    """Write ``settings`` as a settings file (``comment`` as leading ``#`` lines); ``weights_path`` is written
    relative to the file's directory. Returns the path."""
    path = Path(path)
    top: dict[str, Any] = {"torque_limit_nm": settings.torque_limit_nm, "gear_ratio": settings.gear_ratio,
                           "gauge_xi": list(settings.gauge_xi)}
    if settings.weights_path is not None:
        top["weights"] = str(Path(settings.weights_path).resolve().relative_to(path.parent.resolve()))
    controller = {k: v for k, v in settings.controller.items() if k not in ("formats", FRICTION_TABLE)}
    beam = {k: v for k, v in beam_table(settings.beam).items() if k != "gear_ratio"}
    lines = [f"# {line}" for line in comment.splitlines()] + toml_lines(top)
    lines += ["", "[controller]", *toml_lines(controller)]
    if "formats" in settings.controller:
        lines += ["", "[controller.formats]", *toml_lines(dict(settings.controller["formats"]))]
    lines += ["", "[beam]", *toml_lines(beam)]
    if FRICTION_TABLE in settings.controller:
        friction = settings.controller[FRICTION_TABLE]
        table = dataclasses.asdict(friction) if isinstance(friction, FrictionCompensation) else dict(friction)
        lines += ["", f"[{FRICTION_TABLE}]", *toml_lines(table)]
    if settings.margins:
        lines += ["", "[margins]", *toml_lines(settings.margins)]
    path.write_text("\n".join(lines) + "\n")
    return path
