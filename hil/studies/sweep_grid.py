"""What a sweep covers: axes with their values, the settings shared by every point, grid or random sample.

Axis values are given as text (command line, or TOML strings) or lists (TOML): comma-separated items,
each a number, an integer range ``a-b`` (every integer from a to b: seeds, gauges) or ``a-b:n``
(n evenly spaced values from a to b, ends included), or a word for the word-valued axes
(``cost``, ``velocity_estimator``). A point is one value per axis; the grid is every combination,
``sample=N`` draws N of them at random (seeded). ``settings_of`` turns a point into the
``SimSettings`` of its float closed loop — starting from the shipped tuned settings of its length
unless ``untuned`` (``hil.core.tuning_table.with_tuned``: a length without an entry within 1 mm is
refused; the EI and tip-mass factors keep the length's settings, a robustness study of them) — and
``columns_of`` into its row's settings, named as the ``flexlink sim`` options.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.config import ControllerConfig
from flexsim.params import BeamParams
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings
from hil.core.tuning_table import GAUGE_POSITIONS, with_tuned

DEFAULT_BATCH_SIZE = 1000
"""Configurations one batch advances together."""

MAX_POINTS = 1_000_000
"""Largest sweep (points) accepted."""


@dataclass(frozen=True)
class Axis:
    """One sweepable setting: ``kind`` "float", "int" or "word" (then ``words`` are allowed), ``default``, ``help``."""

    kind: str
    default: Any
    help: str
    words: tuple[str, ...] = ()


_BEAM = BeamParams()
AXES: dict[str, Axis] = {
    "length_m": Axis("float", _BEAM.length_m, "beam length [m]"),
    "q": Axis("float", None, "tip-error cost weight Q"),
    "r": Axis("float", None, "torque cost weight R"),
    "s": Axis("float", None, "hub-velocity cost weight S"),
    "learning_rate": Axis("float", None, "learning rate"),
    "cost": Axis("word", None, "cost of the learning rule", ("paper", "extended")),
    "tip_blend": Axis("float", None, "extended cost: tip/hub error blend alpha in [0, 1]"),
    "strain_rate_weight": Axis("float", None, "extended cost: weight W on the strain rate"),
    "c3b": Axis("float", None, "extended cost: torque -> strain-rate gain in dJ/dtau"),
    "velocity_estimator": Axis("word", None, "hub-velocity estimator", ("observer", "tustin", "filtered")),
    "gauges": Axis("int", None, f"strain gauges ({', '.join(map(str, sorted(GAUGE_POSITIONS)))})"),
    "ei_factor": Axis("float", 1.0, "factor on the beam's bending stiffness EI (Young's modulus)"),
    "tip_mass_factor": Axis("float", 1.0, "factor on the tip mass"),
    "modal_damping": Axis("float", _BEAM.modal_damping, "damping ratio of every flexible mode"),
    "seed": Axis("int", 0, "sensor noise seed (flexlink sim --seed)"),
    "weight_seed": Axis("int", None, "seed of the initial network weights (ControllerConfig.weight_seed)"),
}
"""The axes, named as the ``flexlink sim`` options (``--length-m`` -> ``length_m``); None: tuned or default."""
CONTROLLER_AXES = ("q", "r", "s", "learning_rate", "cost", "tip_blend", "strain_rate_weight", "c3b",
                   "velocity_estimator", "weight_seed")

OPTIONS: dict[str, Any] = {
    "duration_s": 100.0,
    "reference": None,
    "integrator": "rk4",
    "fidelity": "exact",
    "modes": _BEAM.n_modes,
    "hub_friction": _BEAM.hub_friction_nms,
    "torque_limit_nm": PlantConfig.torque_limit_nm,
    "realistic_sensors": False,
    "untuned": False,
}
"""Settings shared by every point (``flexlink sim`` names and defaults; reference None: by length)."""

_RANGE = re.compile(r"^\s*(-?[0-9.eE+]+)\s*-\s*(-?[0-9.eE+]+)\s*(?::\s*([0-9]+))?\s*$")


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: ``axes`` (name -> values), ``options`` (shared settings), ``sample`` (None: the full grid)."""

    axes: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=lambda: dict(OPTIONS))
    sample: int | None = None
    sample_seed: int = 0

    @property
    def grid_size(self) -> int:
        """Points of the full grid."""
        return math.prod(len(v) for v in self.axes.values())

    @property
    def size(self) -> int:
        """Points the sweep runs."""
        return self.grid_size if self.sample is None else self.sample


def parse_values(name: str, text: str | list | tuple | int | float) -> tuple[Any, ...]:
    """The values of axis ``name`` from ``text`` (see the module docstring); ``ValueError`` says what is wrong."""
    if name not in AXES:
        raise ValueError(f"sweep axis {name!r} is unknown; choose from {', '.join(AXES)}")
    axis = AXES[name]
    items = list(text) if isinstance(text, (list, tuple)) else str(text).split(",")
    values: list[Any] = []
    for item in items:
        values.extend(_item_values(name, axis, item))
    if not values:
        raise ValueError(f"sweep axis {name}: no values given")
    return tuple(dict.fromkeys(values))


def _item_values(name: str, axis: Axis, item: Any) -> list[Any]:
    if axis.kind == "word":
        word = str(item).strip()
        if word not in axis.words:
            raise ValueError(f"sweep axis {name}: {word!r} is not allowed; choose one of {', '.join(axis.words)}")
        return [word]
    if isinstance(item, (int, float)) and not isinstance(item, bool):
        return [_number(name, axis, item)]
    text = str(item).strip()
    try:
        return [_number(name, axis, float(text))]
    except ValueError as err:
        if "is not an integer" in str(err):
            raise
    match = _RANGE.match(text)
    if match is None:
        raise ValueError(f"sweep axis {name}: {text!r} is neither a number nor a range a-b or a-b:n")
    low, high = float(match.group(1)), float(match.group(2))
    if high < low:
        raise ValueError(f"sweep axis {name}: range {text!r} ends below its start")
    if match.group(3) is not None:
        count = int(match.group(3))
        if not 1 <= count <= 10_000:
            raise ValueError(f"sweep axis {name}: range {text!r} asks for {count} points; allowed 1 <= n <= 10000")
        return [_number(name, axis, float(v)) for v in np.linspace(low, high, count)]
    if axis.kind != "int":
        raise ValueError(f"sweep axis {name}: range {text!r} of a real-valued axis needs a point count, "
                         f"e.g. {match.group(1)}-{match.group(2)}:5")
    return [_number(name, axis, v) for v in range(int(_number(name, axis, low)), int(_number(name, axis, high)) + 1)]


def _number(name: str, axis: Axis, value: float) -> int | float:
    if not math.isfinite(value):
        raise ValueError(f"sweep axis {name}: {value!r} is not a finite number")
    if axis.kind == "int":
        if value != int(value):
            raise ValueError(f"sweep axis {name}: {value!r} is not an integer")
        return int(value)
    return float(value)


def load_toml(path: Path) -> SweepSpec:
    """A sweep from a TOML file: ``[grid]`` axis = values, ``[sweep]`` options plus ``sample`` / ``sample_seed``."""
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"sweep file {str(path)!r}: {err}") from None
    unknown = sorted(set(data) - {"grid", "sweep"})
    if unknown:
        raise ValueError(f"sweep file {str(path)!r}: unknown table(s) {', '.join(unknown)}; allowed [grid], [sweep]")
    axes = {name: parse_values(name, values) for name, values in data.get("grid", {}).items()}
    sweep = dict(data.get("sweep", {}))
    sample, sample_seed = sweep.pop("sample", None), sweep.pop("sample_seed", 0)
    bad = sorted(set(sweep) - set(OPTIONS))
    if bad:
        raise ValueError(f"sweep file {str(path)!r}: unknown [sweep] key(s) {', '.join(bad)}; allowed "
                         f"{', '.join([*OPTIONS, 'sample', 'sample_seed'])}")
    return SweepSpec(axes, dict(OPTIONS) | sweep, sample, sample_seed)


def check_spec(spec: SweepSpec) -> None:
    """``ValueError`` unless the sample size and the number of points are allowed."""
    if spec.sample is not None and (isinstance(spec.sample, bool) or not isinstance(spec.sample, int)
                                    or not 1 <= spec.sample <= MAX_POINTS):
        raise ValueError(f"sweep sample = {spec.sample!r} is not allowed; allowed an integer 1 <= sample <= {MAX_POINTS}")
    if spec.size > MAX_POINTS:
        raise ValueError(f"sweep has {spec.size} points; allowed at most {MAX_POINTS} (use sample)")


def points(spec: SweepSpec) -> Iterator[dict[str, Any]]:
    """Every point of the sweep, in a fixed order: the grid (last axis fastest) or the seeded sample."""
    names = list(spec.axes)
    if spec.sample is None:
        for combination in itertools.product(*(spec.axes[n] for n in names)):
            yield dict(zip(names, combination))
        return
    rng = np.random.default_rng(spec.sample_seed)
    for _ in range(spec.sample):
        yield {n: spec.axes[n][int(rng.integers(len(spec.axes[n])))] for n in names}


def settings_of(point: dict[str, Any], options: dict[str, Any]) -> SimSettings:
    """The float closed loop of ``point`` with the shared ``options`` (``ValueError`` names a bad setting);
    ``options["beam"]``, a ``BeamParams`` (``flexlink sweep --beam``), replaces the built-in beam and its
    ``modes`` / ``hub_friction`` (the length and damping axes still apply when given); ``options["plant_changes"]``
    (``flexlink sweep --scenario``'s ``[[plant_change]]`` entries) change every point's plant."""
    value = {name: point.get(name, axis.default) for name, axis in AXES.items()}
    base = options.get("beam") or BeamParams(hub_friction_nms=options["hub_friction"], n_modes=options["modes"])
    beam = dataclasses.replace(base, length_m=point.get("length_m", base.length_m),
                               modal_damping=point.get("modal_damping", base.modal_damping))
    beam = dataclasses.replace(beam, youngs_modulus_pa=beam.youngs_modulus_pa * value["ei_factor"],
                               tip_mass_kg=beam.tip_mass_kg * value["tip_mass_factor"])
    plant = PlantConfig(beam=beam, fidelity=options["fidelity"], integrator=options["integrator"],
                        torque_limit_nm=options["torque_limit_nm"], realistic_sensors=options["realistic_sensors"],
                        seed=value["seed"], plant_changes=options.get("plant_changes", ()))
    gains = {name: value[name] for name in CONTROLLER_AXES if value[name] is not None}
    if not options["untuned"]:
        plant, gains, _ = with_tuned(plant, gains, value["gauges"])
    elif value["gauges"] is not None:
        if value["gauges"] not in GAUGE_POSITIONS:
            raise ValueError(f"gauges = {value['gauges']!r} is not allowed; choose one of "
                             f"{', '.join(map(str, GAUGE_POSITIONS))}")
        plant = dataclasses.replace(plant, gauge_xi=GAUGE_POSITIONS[value["gauges"]])
    return SimSettings(plant=plant, controller="float", controller_settings=gains, reference=options["reference"],
                       duration_s=options["duration_s"])


def columns_of(point: dict[str, Any], settings: SimSettings, options: dict[str, Any]) -> dict[str, Any]:
    """The settings columns of a result row: every axis (its effective value) and the shared options."""
    config = dataclasses.replace(ControllerConfig(), **settings.controller_settings)
    plant = settings.plant
    row: dict[str, Any] = {name: getattr(config, name) for name in CONTROLLER_AXES}
    row |= {
        "length_m": plant.beam.length_m,
        "gauges": len(plant.gauge_xi),
        "ei_factor": float(point.get("ei_factor", 1.0)),
        "tip_mass_factor": float(point.get("tip_mass_factor", 1.0)),
        "modal_damping": float(point.get("modal_damping", AXES["modal_damping"].default)),
        "seed": plant.seed,
        "velocity_weight": config.velocity_weight,
        "controller": settings.controller,
        "reference": settings.reference,
        "duration_s": settings.duration_s,
        "integrator": plant.integrator,
        "fidelity": plant.fidelity,
        "modes": plant.beam.n_modes,
        "hub_friction": plant.beam.hub_friction_nms,
        "torque_limit_nm": plant.torque_limit_nm,
        "realistic_sensors": plant.realistic_sensors,
        "untuned": bool(options["untuned"]),
    }
    return row
