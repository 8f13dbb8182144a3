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
    [calibration]                # optional: what ``flexlink deploy calibrate`` measured on the rig
    gauge_offset_counts = [655]  #   per gauge: the tare [ADC counts] -> the controller's strain_offset_counts
    gauge_gain = [1.01]          #   per gauge: real / nominal strain-chain slope (0.5..2)
    gauge_polarity = [1]         #   per gauge: +1, or -1 for a bridge wired the other way round
    encoder_zero_counts = 0      #   the encoder count at the calibration's rest position
    torque_sign = 1              #   the hub moved the commanded way (a reversed sign is refused, never stored)
    torque_constant_scale = 0.95 #   delivered / commanded torque (0.5..2): information only

With ``[calibration]`` the controller's ``strain_offset_counts`` is the tare and its
``tip_gain_rad_per_count`` the model's gain per count divided by ``polarity * gauge_gain`` (instead of
the simulated gauge's own offset and the nominal slope); ``[controller]`` may then not name either. A
calibration belongs to the rig it was measured on: in ``sim`` or ``hil run`` it is right for an emulated rig
that was itself calibrated (``flexlink plant --drive ...`` and ``deploy calibrate``), not for another one.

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
from firmware_model.friction_comp import TORQUE_DEADBAND_STATIC_FRACTION, deflection_gain_for
from flexsim.beam_file import beam_from_table, beam_table, toml_lines
from flexsim.params import BeamParams
from hil.core.configure import controller_config_for
from hil.core.plant import Plant, PlantConfig
from hil.core.typecheck import check_types

SETTINGS_NAME = "settings.toml"
"""The file ``flexlink tune --out DIR`` writes in DIR."""
FRICTION_TABLE = "friction_compensation"
"""The top-level table of the friction feed-forward (``ControllerConfig.friction_compensation``)."""
TOP_LEVEL_KEYS = ("torque_limit_nm", "gear_ratio", "gauge_xi", "weights", "controller", "beam", FRICTION_TABLE, "margins",
                  "calibration")
CONTROLLER_KEYS = tuple(f.name for f in dataclasses.fields(ControllerConfig) if f.name not in ("torque_limit_nm", FRICTION_TABLE))
"""``[controller]`` keys: every ``ControllerConfig`` field but ``torque_limit_nm`` and ``friction_compensation``
(top-level)."""
FRICTION_KEYS = tuple(f.name for f in dataclasses.fields(FrictionCompensation))
"""``[friction_compensation]`` keys: the ``FrictionCompensation`` fields."""
MAX_GAUGES = 4
TORQUE_LIMIT_RANGE_NM = (1e-4, 1e3)
"""Allowed ``torque_limit_nm`` [N*m] (``ControllerConfig.torque_limit_nm``'s range)."""
CALIBRATED_FIELDS = ("strain_offset_counts", "tip_gain_rad_per_count")
"""The ``ControllerConfig`` fields a ``[calibration]`` table sets (``[controller]`` may not name them then)."""
GAUGE_GAIN_RANGE = (0.5, 2.0)
"""Allowed ``[calibration] gauge_gain`` entries: real / nominal slope [-] (``flexsim.sensors.GAIN_SCALE_RANGE``)."""
OFFSET_RANGE_COUNTS = (-32768, 32767)
"""Allowed ``[calibration] gauge_offset_counts`` entries [ADC counts] (int16)."""
ENCODER_ZERO_RANGE_COUNTS = (-(2**31), 2**31 - 1)
"""Allowed ``[calibration] encoder_zero_counts`` (int32, as on the wire)."""
TORQUE_SCALE_RANGE = (0.5, 2.0)
"""Allowed ``[calibration] torque_constant_scale`` [-] (``flexsim.actuator.TORQUE_CONSTANT_SCALE_RANGE``)."""


@dataclass(frozen=True)
class Calibration:
    """A rig's calibration (``flexlink deploy calibrate``): per gauge the tare [ADC counts], the real / nominal slope
    and the polarity (+1 / -1); the encoder count at rest; the torque sign (+1: the only one stored) and the
    delivered / commanded torque [-] (information only)."""

    gauge_offset_counts: tuple[int, ...]
    gauge_gain: tuple[float, ...]
    gauge_polarity: tuple[int, ...]
    encoder_zero_counts: int = 0
    torque_sign: int = 1
    torque_constant_scale: float = 1.0

    def table(self) -> dict[str, Any]:
        """The ``[calibration]`` table (lists for tuples)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    def controller_fields(self, model_gains_rad_per_count: tuple[float, ...]) -> dict[str, Any]:
        """The ``ControllerConfig`` fields of this calibration (as a settings file's lists), given the model's nominal
        tip gains per count [rad/count]."""
        return {"strain_offset_counts": list(self.gauge_offset_counts),
                "tip_gain_rad_per_count": [g / (p * k) for g, p, k in
                                           zip(model_gains_rad_per_count, self.gauge_polarity, self.gauge_gain)]}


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
    calibration: Calibration | None = None

    @property
    def gear_ratio(self) -> float:
        """Motor revolutions per hub revolution (the beam's)."""
        return self.beam.gear_ratio

    def plant_config(self, **fields: Any) -> PlantConfig:
        """The plant of these settings; ``fields`` set other ``PlantConfig`` fields (fidelity, seed, ...) or override
        these (an explicit ``torque_limit_nm``)."""
        own = {"beam": self.beam, "gauge_xi": self.gauge_xi, "torque_limit_nm": self.torque_limit_nm}
        return PlantConfig(**(own | fields))

    def calibrated_controller(self) -> dict[str, Any]:
        """``controller`` with the ``[calibration]``'s tare and gains (``Calibration.controller_fields``), if any."""
        if self.calibration is None:
            return self.controller
        nominal = controller_config_for(Plant(self.plant_config())).tip_gain_rad_per_count
        return self.controller | self.calibration.controller_fields(nominal)

    def controller_settings(self) -> dict[str, Any]:
        """The calibrated ``controller`` as ``ControllerConfig`` keyword arguments (lists as tuples, ``formats`` built)."""
        return controller_settings_of(self.calibrated_controller())

    def controller_config(self) -> ControllerConfig:
        """The ``ControllerConfig`` every verb builds from these settings (on ``plant_config()``)."""
        return controller_config_for(Plant(self.plant_config()), **self.controller_settings())


def friction_compensation_of(beam: BeamParams) -> dict[str, Any] | None:
    """The ``[friction_compensation]`` table that cancels ``beam``'s dry hub friction (its Coulomb, static and
    Stribeck fields, on; the default deadbands; the standstill sign from the beam: ``friction_comp.deflection_gain_for``
    its EI and length, dtau = ``TORQUE_DEADBAND_STATIC_FRACTION`` Ts), None for a beam without dry friction."""
    if not beam.has_dry_friction:
        return None
    table = {"enabled": True, "coulomb_nm": beam.coulomb_friction_nm, "static_nm": beam.static_friction_nm,
             "stribeck_velocity_rad_s": beam.stribeck_velocity_rad_s}
    if beam.static_friction_nm > 0.0:
        table |= {"standstill_direction": "beam",
                  "deflection_gain_nm_per_rad": deflection_gain_for(beam.flexural_rigidity_nm2, beam.length_m),
                  "torque_deadband_nm": TORQUE_DEADBAND_STATIC_FRACTION * beam.static_friction_nm}
    return table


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
    calibration = None
    if "calibration" in data:
        calibration = calibration_from_table(data["calibration"], f"{where} [calibration]", len(gauge_xi))
        named = sorted(set(CALIBRATED_FIELDS) & set(controller))
        if named:
            raise ValueError(f"{where}: [controller] {', '.join(named)} is not allowed with a [calibration] table, "
                             "which sets it; remove one of them")
    return ControllerSettings(
        beam=beam_from_table(beam, f"{where} [beam]"), controller=controller, gauge_xi=gauge_xi,
        torque_limit_nm=float(torque_limit_nm), weights_path=_weights(where, data.get("weights"), directory),
        margins=dict(data.get("margins", {})), calibration=calibration,
    )


def calibration_from_table(table: Any, where: str, gauges: int) -> Calibration:
    """The ``Calibration`` of a ``[calibration]`` table for ``gauges`` gauges; ``ValueError`` starting with ``where``
    naming the field and its allowed range."""
    if not isinstance(table, dict):
        raise ValueError(f"{where} = {table!r} must be a table ([calibration] in TOML)")
    known = tuple(f.name for f in dataclasses.fields(Calibration))
    _check_keys(where, table, known)
    missing = [k for k in ("gauge_offset_counts", "gauge_gain", "gauge_polarity") if k not in table]
    if missing:
        raise ValueError(f"{where}: missing key(s) {', '.join(missing)}; each a list of one entry per gauge ({gauges})")
    offsets = _per_gauge(where, "gauge_offset_counts", table["gauge_offset_counts"], gauges)
    gains = _per_gauge(where, "gauge_gain", table["gauge_gain"], gauges)
    polarity = _per_gauge(where, "gauge_polarity", table["gauge_polarity"], gauges)
    for value in offsets:
        _check_integer(where, "gauge_offset_counts[i]", value, *OFFSET_RANGE_COUNTS)
    for value in gains:
        _check_number(where, "gauge_gain[i]", value, *GAUGE_GAIN_RANGE)
    for value in polarity:
        if isinstance(value, bool) or value not in (1, -1):
            raise ValueError(f"{where}: gauge_polarity[i] = {value!r} is not allowed; allowed 1 or -1")
    zero = table.get("encoder_zero_counts", 0)
    _check_integer(where, "encoder_zero_counts", zero, *ENCODER_ZERO_RANGE_COUNTS)
    sign = table.get("torque_sign", 1)
    if isinstance(sign, bool) or sign != 1:
        raise ValueError(f"{where}: torque_sign = {sign!r} is not allowed; allowed 1 (a reversed torque sign is fixed "
                         "at the motor or the drive, not in the settings: swap two motor phases or the drive's "
                         "direction, then calibrate again)")
    scale = table.get("torque_constant_scale", 1.0)
    _check_number(where, "torque_constant_scale", scale, *TORQUE_SCALE_RANGE)
    return Calibration(tuple(int(v) for v in offsets), tuple(float(v) for v in gains), tuple(int(v) for v in polarity),
                       int(zero), 1, float(scale))


def _per_gauge(where: str, name: str, value: Any, gauges: int) -> list[Any]:
    if not isinstance(value, list) or len(value) != gauges:
        raise ValueError(f"{where}: {name} = {value!r} must be a list of {gauges} entries (one per gauge in gauge_xi)")
    return value


def _check_integer(where: str, name: str, value: Any, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{where}: {name} = {value!r} is not allowed; allowed an integer {low} <= {name} <= {high}")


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
    if settings.calibration is not None:
        lines += ["", "[calibration]", *toml_lines(settings.calibration.table())]
    path.write_text("\n".join(lines) + "\n")
    return path
