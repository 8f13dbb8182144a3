"""HIL scenarios: what to run, the faults to inject and the pass criteria, from a TOML file.

A scenario file (``hil/rig/scenarios/*.toml``; JSON with the same structure is accepted too)::

    name = "nominal"
    description = "..."
    controller = "fixed"              # fixed | float | baseline | ...   (hil.core.controllers)
    reference = "square:0.5:20"        # hil.core.reference spec; default: by length (default_reference)
    duration_s = 20.0
    timing = "realtime"               # realtime | lockstep
    node_id = 0
    [drive]                           # profile = "flexlink" | "odrive" | "cia402", node_id, fault_at_s (hil.nodes.drives.profile)
    tuned = true                      # start from hil/core/tuned/tuned.json for the beam's length (an entry
                                      #   within 1 mm; the CLI tunes a beam without one on the spot;
                                      #   [controller_settings] and [plant] gauge_xi override it)
    recover = false                   # true: the host answers a FAULT with reset + enable (resyncs the loop)
    bitrate_bps = 500000              # the CAN bus the run stands for; its load is checked (<= 60 %)
    [beam]                            # a beam file's keys (flexsim.beam_file: BeamParams fields), e.g. length_m = 0.4
    [plant]                           # scalar hil.core.plant.PlantConfig fields (integrator, seed, ...)
    [controller_settings]             # ControllerConfig fields (q, r, s, learning_rate, ...)
    [pass]                            # PassCriteria fields
    [[fault]]                         # any number, each one of:
    kind = "drop"    node = "plant"   start_s = 2  end_s = 4  fraction = 0.1        # link faults
    kind = "delay"   node = "controller" ... fraction = 0.1  delay_s = 0.004        #   (hil.can.fault_injection)
    kind = "corrupt" / "silent"
    kind = "stuck" | "dropout" | "noise_burst" | "bias"  sensor = "encoder"|"strain"  magnitude = ...
    kind = "saturation"  magnitude = 0.1                                              # actuator limit [N*m]
    [[parameters]]                    # host commands answered by a ParamAck, in file order
    name = "learning_rate"  value = 0.05  at = "before_enable"    # a RUNTIME_PARAMETERS field
    name = "q"  value = 2.0  at_s = 10.0                          # timed: disable, write, ParamAck, enable
    name = "reset_weights"  at_s = 15.0                           # ModeCommand reset_weights (no value)
    [[plant_change]]                  # the plant changes during the run (flexsim.plant_change), any number:
    at_s = 60.0  tip_mass_kg = 0.1                                # a step at 60 s
    at_s = 0.0  ramp_s = 120.0  youngs_modulus_pa = 56.8e9        # a ramp over 120 s (<= 100 steps of >= 0.25 s)
                                      #   fields: tip_mass_kg, youngs_modulus_pa, hub_friction_nms,
                                      #   coulomb_friction_nm, static_friction_nm, modal_damping,
                                      #   torque_constant_scale, gauge_gain_scale
    [suite]                           # the cases `flexlink hil suite` makes of this file (SuiteGrid)
    length_m = [0.4, 0.8]             #   beam lengths [m] (BeamParams' range), each once
    seed = [1, 2]                     #   plant sensor-noise seeds, 0 <= seed < 2**32, each once

A ``[suite]`` table parametrises the scenario for ``flexlink hil suite`` (``hil.rig.suite``): one
case per combination of its lists (here 4), named ``name[length_m=0.4,seed=1]``, each the file
with ``[beam] length_m`` / ``[plant] seed`` set to that combination (``suite_cases``). ``flexlink
hil run`` runs the file's own values and ignores the table (it is checked all the same).

A ``[[parameters]]`` entry without ``at``/``at_s`` is sent before the first enable. The firmware
takes writes only in INIT/READY, so at a time ``at_s`` the orchestrator's host sends
ModeCommand disable, the due commands one at a time (each waits for its ParamAck), then enable;
the controller answers the samples in between with zero torque (``hil.rig.run``). Values travel
as ``round(value / 1e-6)`` (the DBC factor) and are checked on that wire value.

The period is ``[plant] period_s`` (default the paper's 8 ms; ``--period-s 0.001`` for 1 kHz):
the controller's configuration follows the plant's, and the nodes scale their watchdogs and
spin margin to it and decimate telemetry and modal truth frames to one set per 8 ms. The frames
per second that period makes must fit ``bitrate_bps`` (``hil.rig.busload.check_bus_load``:
at most 60 % at worst-case frame length; 1 kHz needs 1 Mbit/s).

Every value is checked when the scenario is built (``ValueError`` naming the key), before
anything runs. ``Scenario.data`` is the plain dict, so the orchestrator hands the resolved
scenario (file + command-line overrides) to the node processes as one JSON file.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_model.baseline import COST_PARAMETERS
from firmware_model.config import RUNTIME_PARAMETERS, ControllerConfig
from flexsim.faults import ACTUATOR_FAULT_KINDS, SENSOR_FAULT_KINDS, Fault
from flexsim.beam_file import beam_from_table, beam_table
from flexsim.params import BeamParams
from flexsim.plant_change import CHANGE_FIELDS, PlantChange
from hil.can.contract import PARAM_NAMES, PARAM_SCALE
from hil.can.fault_injection import LINK_FAULT_KINDS, LinkFault
from hil.can.protocol import check_node_id, message
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings
from hil.core.settings_file import ControllerSettings, controller_settings_of
from hil.nodes.drives.base import PROFILES
from hil.nodes.drives.profile import DriveSettings, drive_settings
from hil.core.tuning_table import with_tuned
from hil.core.typecheck import check_table, check_tables, check_types
from hil.rig.busload import DEFAULT_BITRATE_BPS, check_bus_load

SCENARIO_DIR = Path(__file__).with_name("scenarios")
DEFAULT_DURATION_S = 20.0
TIMING_MODES = ("realtime", "lockstep")
EXPECTED_FAULTS = ("none", "controller_sensor_timeout", "plant_watchdog", "any")
SENSORS = ("encoder", "strain")
TOP_LEVEL_KEYS = {"name", "description", "controller", "reference", "duration_s", "timing", "node_id", "recover",
                  "weights_path", "tuned", "drive", "beam", "plant", "controller_settings", "pass", "fault",
                  "parameters", "bitrate_bps", "suite", "plant_change"}
RESET_WEIGHTS = "reset_weights"
BEFORE_ENABLE = "before_enable"
PARAM_IDS = {name: param_id for param_id, name in PARAM_NAMES.items()}
PARAM_RAW_RANGE = (round(message("ParamCommand").get_signal_by_name("param_value").minimum / PARAM_SCALE),
                   round(message("ParamCommand").get_signal_by_name("param_value").maximum / PARAM_SCALE))
PLANT_FIELDS_NOT_IN_FILE = {"beam", "encoder_faults", "strain_faults", "actuator_faults", "plant_changes"}
SEED_LIMIT = 2**32
"""``[suite] seed`` values are integers 0 <= seed < SEED_LIMIT (numpy's legacy seed range)."""


@dataclass(frozen=True)
class _TopLevel:
    """The types of a scenario file's top-level scalar keys (for ``check_types``)."""

    name: str
    description: str
    controller: str
    reference: str
    duration_s: float
    timing: str
    node_id: int
    weights_path: str
    recover: bool
    bitrate_bps: int


@dataclass(frozen=True)
class PassCriteria:
    """When a HIL run passes.

    expect_fault: "none" (no FAULT on either side), "controller_sensor_timeout" (the controller
    must latch SENSOR_TIMEOUT), "plant_watchdog" (the plant's watchdog must trip), "any".
    max_settling_time_s, max_overshoot_pct: limits on the last step (``hil.core.metrics``); None: unchecked.
    require_converged: the ``hil.core.metrics`` verdict must be "converged" (the last 3 complete
        steps settled; a run too short for that fails). Default True; ``false`` opts out, and the
        summary lists the criterion as "not required".
    max_deadline_misses: allowance of deadline misses (real time) or unanswered samples
        (lock-step); None: the default, 1 per started minute in real time, 0 in lock-step
        (``hil.rig.criteria.deadline_allowance``).
    """

    expect_fault: str = "none"
    max_settling_time_s: float | None = None
    max_overshoot_pct: float | None = None
    require_converged: bool = True
    max_deadline_misses: int | None = None

    def __post_init__(self) -> None:
        if self.expect_fault not in EXPECTED_FAULTS:
            raise ValueError(f"pass.expect_fault = {self.expect_fault!r} is not allowed; "
                             f"choose one of {', '.join(EXPECTED_FAULTS)}")
        if not isinstance(self.require_converged, bool):
            raise ValueError(f"pass.require_converged = {self.require_converged!r} is not allowed; use true or false")
        misses = self.max_deadline_misses
        if misses is not None and (isinstance(misses, bool) or not isinstance(misses, int) or misses < 0):
            raise ValueError(f"pass.max_deadline_misses = {misses!r} is out of range; allowed an integer >= 0")


@dataclass(frozen=True)
class HostCommand:
    """One host command of ``[[parameters]]``, answered by a ParamAck.

    name: a ``RUNTIME_PARAMETERS`` field (a ParamCommand) or ``"reset_weights"`` (ModeCommand 6).
    raw_value: the ParamCommand's wire value (physical value / ``PARAM_SCALE``); 0 for reset_weights.
    at_s: plant time [s] of a timed command; None: before the first enable.
    """

    name: str
    raw_value: int = 0
    at_s: float | None = None

    @property
    def value(self) -> float | None:
        """The physical value the controller receives (None for reset_weights)."""
        return None if self.name == RESET_WEIGHTS else self.raw_value * PARAM_SCALE

    @property
    def param_id(self) -> int:
        """The ParamCommand ``param_id`` (0 for reset_weights, as its ParamAck echoes)."""
        return PARAM_IDS.get(self.name, 0)

    def describe(self) -> str:
        """``learning_rate = 0.05 (before enable)`` / ``reset_weights (at 15 s)``."""
        what = self.name if self.value is None else f"{self.name} = {self.value:.6g}"
        when = "before enable" if self.at_s is None else f"at {self.at_s:g} s"
        return f"{what} ({when})"


@dataclass(frozen=True)
class SuiteGrid:
    """A scenario's ``[suite]`` table: the values its suite cases take, one case per combination.

    length_m: beam lengths [m] (``[beam] length_m`` of each case); empty: the file's own.
    seed: plant sensor-noise seeds (``[plant] seed`` of each case); empty: the file's own.
    """

    length_m: tuple[float, ...] = ()
    seed: tuple[int, ...] = ()

    def combinations(self) -> list[dict[str, float | int]]:
        """Every combination as ``{field: value}`` in file order (length outermost); ``[{}]`` when empty."""
        lists = [(name, values) for name, values in (("length_m", self.length_m), ("seed", self.seed)) if values]
        return [dict(zip([name for name, _ in lists], values)) for values in
                itertools.product(*(values for _, values in lists))]


@dataclass(frozen=True)
class Scenario:
    """A resolved scenario: simulation settings, timing, link faults, pass criteria, the raw dict."""

    name: str
    settings: SimSettings
    timing: str
    node_id: int
    link_faults: tuple[LinkFault, ...]
    passes: PassCriteria
    data: dict[str, Any]
    parameters: tuple[HostCommand, ...] = ()
    drive: DriveSettings = DriveSettings()
    recover: bool = False
    bitrate_bps: int = DEFAULT_BITRATE_BPS
    suite: SuiteGrid = SuiteGrid()

    def faults_of(self, node: str) -> tuple[LinkFault, ...]:
        """The link faults on ``node``'s send path."""
        return tuple(f for f in self.link_faults if f.node == node)


def load_scenario(path: str | Path, **overrides: Any) -> Scenario:
    """Read a TOML (or JSON) scenario file and apply ``overrides`` (see ``with_overrides``)."""
    return scenario_from_dict(with_overrides(read_scenario_file(path), **overrides))


def read_scenario_file(path: str | Path) -> dict[str, Any]:
    """The plain dict of a TOML (or JSON) scenario file, ``name`` (the file's stem) and ``duration_s``
    defaulted; not yet checked (``scenario_from_dict`` does that)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"scenario file {str(path)!r} does not exist")
    text = path.read_text()
    try:
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"scenario file {str(path)!r}: {err}") from None
    data.setdefault("name", path.stem)
    data.setdefault("duration_s", DEFAULT_DURATION_S)
    return data


def with_overrides(data: dict[str, Any], *, length_m: float | None = None, controller: str | None = None,
                   reference: str | None = None, duration_s: float | None = None,
                   timing: str | None = None, period_s: float | None = None,
                   bitrate_bps: int | None = None, drive: str | None = None,
                   node_id: int | None = None, beam: BeamParams | None = None,
                   settings: ControllerSettings | None = None) -> dict[str, Any]:
    """A copy of scenario ``data`` with the command-line settings that are not None applied; ``beam`` (a beam
    file's) becomes the ``[beam]`` table, refused when the scenario has one; ``settings`` (a settings file's, see
    ``with_settings``) replace the tuned table."""
    data = json.loads(json.dumps(data))
    if beam is not None:
        if "beam" in data:
            raise ValueError("--beam is not allowed with a scenario that has a [beam] table; use one of them")
        data["beam"] = beam_table(beam)
    if settings is not None:
        data = with_settings(data, settings)
    top = {"controller": controller, "reference": reference, "duration_s": duration_s, "timing": timing,
           "bitrate_bps": bitrate_bps}
    data.update({k: v for k, v in top.items() if v is not None})
    if length_m is not None:
        data.setdefault("beam", {})["length_m"] = length_m
    if period_s is not None:
        data.setdefault("plant", {})["period_s"] = period_s
    if drive is not None:
        data.setdefault("drive", {})["profile"] = drive
    if node_id is not None:
        if data.get("drive", {}).get("profile", "flexlink") == "flexlink":
            data["node_id"] = node_id
        else:
            data["drive"]["node_id"] = node_id
    return data


def with_settings(data: dict[str, Any], settings: ControllerSettings) -> dict[str, Any]:
    """Scenario ``data`` run with a settings file (``hil.core.settings_file``): its beam as ``[beam]`` (refused when
    the scenario has one), its torque limit as a ``[plant]`` default, its calibration's encoder zero as a ``[drive]``
    default, and its controller (``with_controller``)."""
    if "beam" in data:
        raise ValueError("--settings is not allowed with a scenario that has a [beam] table; the settings file gives "
                         "the beam")
    data["beam"] = beam_table(settings.beam)
    data.setdefault("plant", {}).setdefault("torque_limit_nm", settings.torque_limit_nm)
    if settings.calibration is not None:
        data.setdefault("drive", {}).setdefault("encoder_zero_counts", settings.calibration.encoder_zero_counts)
    return with_controller(data, settings)


def with_controller(data: dict[str, Any], settings: ControllerSettings) -> dict[str, Any]:
    """Scenario ``data`` with the controller of ``settings`` instead of the tuned table: its gauges as a ``[plant]``
    default, its ``ControllerConfig`` fields under the scenario's own ``[controller_settings]``, its weights unless
    the scenario names some, and ``tuned = false``."""
    data.setdefault("plant", {}).setdefault("gauge_xi", list(settings.gauge_xi))
    data["controller_settings"] = settings.calibrated_controller() | data.get("controller_settings", {})
    data["tuned"] = False
    if settings.weights_path is not None:
        data.setdefault("weights_path", settings.weights_path)
    return data


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Build and check a scenario from its plain-dict form."""
    unknown = set(data) - TOP_LEVEL_KEYS
    if unknown:
        raise ValueError(f"scenario: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(TOP_LEVEL_KEYS))}")
    check_types("scenario", _TopLevel, data)
    timing = data.get("timing", "realtime")
    if timing not in TIMING_MODES:
        raise ValueError(f"scenario timing = {timing!r} is not allowed; choose one of {', '.join(TIMING_MODES)}")
    node_id = data.get("node_id", 0)
    check_node_id(node_id)
    faults = [_fault(i, entry) for i, entry in enumerate(check_tables("scenario fault", data.get("fault", [])))]
    plant_table = check_table("scenario plant", data.get("plant", {}))
    changes = plant_changes_of(data.get("plant_change", []), data.get("duration_s", DEFAULT_DURATION_S))
    plant = _plant_config(check_table("scenario beam", data.get("beam", {})), plant_table,
                          [f for f in faults if isinstance(f[1], Fault)], changes)
    controller_settings = check_table("scenario controller_settings", data.get("controller_settings", {}))
    check_types("scenario controller_settings", ControllerConfig, controller_settings)
    controller_settings = controller_settings_of(controller_settings)
    tuned = data.get("tuned", True)
    if not isinstance(tuned, bool):
        raise ValueError(f"scenario tuned = {tuned!r} is not allowed; choose true or false")
    if tuned:
        tuned_plant, controller_settings, _ = with_tuned(plant, controller_settings)
        plant = plant if "gauge_xi" in plant_table else tuned_plant
    settings_fields = {k: data[k] for k in ("controller", "reference", "duration_s", "weights_path") if k in data}
    settings = SimSettings(plant=plant, controller_settings=controller_settings, **settings_fields)
    if settings.controller_settings.get("tip_source") == "truth":
        raise ValueError("scenario controller_settings.tip_source = 'truth' is not allowed: over CAN the controller "
                         "never reads plant truth")
    bitrate_bps = data.get("bitrate_bps", DEFAULT_BITRATE_BPS)
    check_bus_load(settings, bitrate_bps)
    return Scenario(
        name=str(data.get("name", "unnamed")),
        settings=settings,
        timing=timing,
        node_id=node_id,
        link_faults=tuple(f for _, f in faults if isinstance(f, LinkFault)),
        passes=_pass_criteria(check_table("scenario pass", data.get("pass", {}))),
        data=data,
        parameters=_host_commands(data.get("parameters", []), settings),
        drive=_drive(check_table("scenario drive", data.get("drive", {}))),
        recover=bool(data.get("recover", False)),
        bitrate_bps=bitrate_bps,
        suite=suite_grid(data.get("suite", {})),
    )


def suite_grid(table: Any) -> SuiteGrid:
    """The checked ``[suite]`` table (``ValueError`` naming the field and its allowed values)."""
    table = check_table("scenario suite", table)
    _check_keys("suite", table, {f.name for f in dataclasses.fields(SuiteGrid)})
    lengths = _suite_list("length_m", table["length_m"], _suite_length) if "length_m" in table else []
    seeds = _suite_list("seed", table["seed"], _suite_seed) if "seed" in table else []
    return SuiteGrid(length_m=tuple(float(v) for v in lengths), seed=tuple(seeds))


def _suite_list(name: str, values: Any, check: Callable[[str, Any], None]) -> list[Any]:
    """``[suite] name``: a non-empty list of distinct values, each passed through ``check``."""
    if not isinstance(values, list) or not values:
        raise ValueError(f"scenario suite.{name} = {values!r} is not allowed; it must be a non-empty list")
    for index, value in enumerate(values):
        check(f"scenario suite.{name}[{index}]", value)
    if len(set(values)) != len(values):
        raise ValueError(f"scenario suite.{name} = {values!r} lists a value twice; each case must differ")
    return values


def _suite_length(where: str, value: Any) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ValueError(f"{where} = {value!r} has the wrong type; it must be a number [m]")
    try:
        BeamParams().with_length(float(value))
    except ValueError as err:
        raise ValueError(f"{where} = {value!r} is out of range: {err}") from None


def _suite_seed(where: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < SEED_LIMIT:
        raise ValueError(f"{where} = {value!r} is out of range; allowed an integer 0 <= seed < 2**32")


def suite_cases(data: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """The concrete scenarios ``(name, data)`` a scenario dict stands for in a suite (``SuiteGrid``):
    the dict itself without ``[suite]``, once per combination, named ``name[length_m=0.4,seed=1]``
    (just ``name`` without a ``[suite]`` table), with ``[beam] length_m`` / ``[plant] seed`` set."""
    base = {k: v for k, v in json.loads(json.dumps(data)).items() if k != "suite"}
    name = str(base.get("name", "unnamed"))
    cases = []
    for combination in suite_grid(data.get("suite", {})).combinations():
        case = json.loads(json.dumps(base))
        if "length_m" in combination:
            case.setdefault("beam", {})["length_m"] = combination["length_m"]
        if "seed" in combination:
            case.setdefault("plant", {})["seed"] = combination["seed"]
        label = ",".join(f"{field}={value:g}" if isinstance(value, float) else f"{field}={value}"
                         for field, value in combination.items())
        case["name"] = f"{name}[{label}]" if label else name
        cases.append((case["name"], case))
    return cases


def _drive(table: dict[str, Any]) -> DriveSettings:
    check_types("scenario drive", DriveSettings, table)
    return drive_settings(table)


def plant_changes_of(entries: Any, duration_s: float) -> tuple[PlantChange, ...]:
    """The checked ``[[plant_change]]`` entries of a run of ``duration_s`` [s] (``ValueError`` naming the entry, the
    field and its allowed range): ``at_s`` (0 <= at_s < duration_s), optional ``ramp_s`` (>= 0) and at least one
    ``flexsim.plant_change.CHANGE_FIELDS`` field."""
    changes = []
    for index, entry in enumerate(check_tables("scenario plant_change", entries)):
        where = f"scenario plant_change[{index}]"
        _check_keys(where, entry, {"at_s", "ramp_s", *CHANGE_FIELDS})
        if "at_s" not in entry:
            raise ValueError(f"{where}.at_s is missing; allowed 0 <= at_s < duration_s ({duration_s:g})")
        _change_number(where, "at_s", entry["at_s"], 0.0, duration_s, below_high=True)
        _change_number(where, "ramp_s", entry.get("ramp_s", 0.0), 0.0, 1e5)
        values = {k: v for k, v in entry.items() if k not in ("at_s", "ramp_s")}
        if not values:
            raise ValueError(f"{where} sets no field; allowed: {', '.join(CHANGE_FIELDS)}")
        for name, value in values.items():
            _change_number(where, name, value, *CHANGE_FIELDS[name][1:])
        changes.append(PlantChange.of(float(entry["at_s"]), {k: float(v) for k, v in values.items()},
                                      float(entry.get("ramp_s", 0.0))))
    return tuple(changes)


def _change_number(where: str, name: str, value: Any, low: float, high: float, below_high: bool = False) -> None:
    """``ValueError`` unless ``value`` is a finite number in ``[low, high]`` (``[low, high)`` with ``below_high``)."""
    upper = "<" if below_high else "<="
    allowed = f"allowed {low:g} <= {name} {upper} {high:g}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}.{name} = {value!r} is not a finite number; {allowed}")
    if not low <= value <= high or (below_high and value >= high):
        raise ValueError(f"{where}.{name} = {value!r} is out of range; {allowed}")


def _plant_config(beam: dict[str, Any], plant: dict[str, Any], faults: list[tuple[str, Fault]],
                  changes: tuple[PlantChange, ...] = ()) -> PlantConfig:
    plant_fields = {f.name for f in dataclasses.fields(PlantConfig)} - PLANT_FIELDS_NOT_IN_FILE
    _check_keys("plant", plant, plant_fields)
    check_types("scenario plant", PlantConfig, plant)
    plant_values = {k: tuple(v) if isinstance(v, list) else v for k, v in plant.items()}
    return PlantConfig(
        beam=beam_from_table(beam, "scenario [beam]"),
        encoder_faults=tuple(f for target, f in faults if target == "encoder"),
        strain_faults=tuple(f for target, f in faults if target == "strain"),
        actuator_faults=tuple(f for target, f in faults if target == "actuator"),
        plant_changes=changes,
        **plant_values,
    )


def _fault(index: int, entry: dict[str, Any]) -> tuple[str, Fault | LinkFault]:
    where = f"scenario fault[{index}]"
    kind = entry.get("kind")
    entry = {k: v for k, v in entry.items() if k != "kind"}
    if kind in LINK_FAULT_KINDS:
        _check_keys(where, entry, {"node", "start_s", "end_s", "fraction", "delay_s"})
        check_types(where, LinkFault, entry)
        return "link", LinkFault(kind=kind, **entry)
    if kind in SENSOR_FAULT_KINDS:
        _check_keys(where, entry, {"sensor", "start_s", "end_s", "magnitude"})
        sensor = entry.pop("sensor", None)
        check_types(where, Fault, entry)
        if sensor not in SENSORS:
            raise ValueError(f"{where}.sensor = {sensor!r} is not allowed; choose one of {', '.join(SENSORS)}")
        return sensor, Fault(kind=kind, **entry)
    if kind in ACTUATOR_FAULT_KINDS:
        _check_keys(where, entry, {"start_s", "end_s", "magnitude"})
        check_types(where, Fault, entry)
        return "actuator", Fault(kind=kind, **entry)
    kinds = LINK_FAULT_KINDS + SENSOR_FAULT_KINDS + ACTUATOR_FAULT_KINDS
    raise ValueError(f"{where}.kind = {kind!r} is not allowed; choose one of {', '.join(kinds)}")


def _host_commands(entries: list[dict[str, Any]], settings: SimSettings) -> tuple[HostCommand, ...]:
    """The checked ``[[parameters]]`` entries in the order they are sent (before enable first, then by time)."""
    if not isinstance(entries, list) or not all(isinstance(entry, dict) for entry in entries):
        raise ValueError("scenario parameters must be a list of tables ([[parameters]] in TOML)")
    commands = [_host_command(f"scenario parameters[{i}]", entry, settings) for i, entry in enumerate(entries)]
    return tuple(sorted(commands, key=lambda c: -1.0 if c.at_s is None else c.at_s))


def _host_command(where: str, entry: dict[str, Any], settings: SimSettings) -> HostCommand:
    """One ``[[parameters]]`` entry: name, value (not for reset_weights) and when."""
    _check_keys(where, entry, {"name", "value", "at", "at_s"})
    name = entry.get("name")
    if name not in (*RUNTIME_PARAMETERS, RESET_WEIGHTS):
        raise ValueError(f"{where}.name = {name!r} is not allowed; choose one of "
                         f"{', '.join((*RUNTIME_PARAMETERS, RESET_WEIGHTS))}")
    if settings.controller == "baseline" and name not in COST_PARAMETERS:
        raise ValueError(f"{where}.name = {name!r}: the baseline controller takes only {', '.join(COST_PARAMETERS)}")
    command = HostCommand(name, _raw_value(where, name, entry), _at_s(where, entry, settings.duration_s))
    if command.value is not None:
        try:
            ControllerConfig().with_parameter(name, command.value)
        except ValueError as err:
            raise ValueError(f"{where}.value = {entry['value']!r}: {err}") from None
    return command


def _raw_value(where: str, name: str, entry: dict[str, Any]) -> int:
    """The ParamCommand wire value of ``entry['value']`` (``reset_weights`` takes none)."""
    value = entry.get("value")
    if name == RESET_WEIGHTS:
        if value is not None:
            raise ValueError(f"{where}.value = {value!r}: reset_weights takes no value")
        return 0
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{where}.value = {value!r}: {name} needs a finite number")
    low, high = PARAM_RAW_RANGE
    raw = round(value / PARAM_SCALE)
    if not low <= raw <= high:
        raise ValueError(f"{where}.value = {value!r} does not fit the ParamCommand; allowed "
                         f"{low * PARAM_SCALE:.6f} <= value <= {high * PARAM_SCALE:.6f}")
    return raw


def _at_s(where: str, entry: dict[str, Any], duration_s: float) -> float | None:
    """None for ``at = "before_enable"`` (the default), else ``at_s`` inside the run."""
    if "at" in entry and "at_s" in entry:
        raise ValueError(f"{where}: give either at = {BEFORE_ENABLE!r} or at_s, not both")
    if entry.get("at", BEFORE_ENABLE) != BEFORE_ENABLE:
        raise ValueError(f"{where}.at = {entry['at']!r} is not allowed; the only named time is {BEFORE_ENABLE!r} "
                         "(use at_s for a time)")
    at_s = entry.get("at_s")
    if at_s is None:
        return None
    if not isinstance(at_s, (int, float)) or isinstance(at_s, bool) or not 0.0 < at_s < duration_s:
        raise ValueError(f"{where}.at_s = {at_s!r} is out of range; allowed 0 < at_s < duration_s ({duration_s:g})")
    return float(at_s)


def _pass_criteria(values: dict[str, Any]) -> PassCriteria:
    _check_keys("pass", values, {f.name for f in dataclasses.fields(PassCriteria)})
    check_types("scenario pass", PassCriteria, values)
    return PassCriteria(**values)


def _check_keys(where: str, values: dict[str, Any], allowed: set[str]) -> None:
    unknown = set(values) - allowed
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; allowed: {', '.join(sorted(allowed))}")


def builtin_scenario(name: str) -> Path:
    """The path of the shipped scenario ``name`` (``ValueError`` listing them if absent)."""
    path = SCENARIO_DIR / f"{name}.toml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))
        raise ValueError(f"no built-in scenario {name!r}; known: {known}")
    return path


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """The scenario arguments shared by ``flexlink hil run``, ``plant`` and ``controller``."""
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML/JSON file, or the name of a shipped one "
                        f"({', '.join(sorted(p.stem for p in SCENARIO_DIR.glob('*.toml')))})")
    parser.add_argument("--length-m", type=float, help="beam length [m] (default 0.4)")
    parser.add_argument("--controller", help="controller kind: fixed, float, baseline, ... (default fixed)")
    parser.add_argument("--reference", help="reference spec (default square:0.5:20 up to 1.4 m, square:0.5:40 beyond)")
    parser.add_argument("--duration-s", type=float, help=f"simulated duration [s] (default {DEFAULT_DURATION_S:g})")
    parser.add_argument("--timing", choices=TIMING_MODES, help="realtime (deadlines) or lockstep (default realtime)")
    parser.add_argument("--period-s", type=float, help="control period [s] (default 0.008, the paper's; 0.001: 1 kHz)")
    parser.add_argument("--drive", choices=PROFILES, help="drive profile: flexlink (the project's frames), odrive "
                        "(CANSimple 0.6.x + a gauge node) or cia402 (CANopen CiA 402, SYNC-driven, + a gauge node); "
                        "default flexlink")
    parser.add_argument("--node-id", type=int, help="the drive's node id (odrive 0..63, cia402 1..127, default 1); with flexlink the "
                        "arm's node id 0..7")


def scenario_from_args(args: argparse.Namespace, beam: BeamParams | None = None,
                       settings: ControllerSettings | None = None) -> Scenario:
    """The scenario named by ``args.scenario`` (or the defaults) with the command-line overrides, ``beam``
    (``--beam``'s) and ``settings`` (``--settings``'), both checked by the caller."""
    return scenario_from_dict(scenario_data_from_args(args, beam, settings))


def scenario_data_from_args(args: argparse.Namespace, beam: BeamParams | None = None,
                            settings: ControllerSettings | None = None) -> dict[str, Any]:
    """The plain-dict scenario of ``scenario_from_args``, before it is built and checked."""
    overrides = {"beam": beam, "settings": settings, "length_m": args.length_m, "controller": args.controller,
                 "reference": args.reference, "duration_s": args.duration_s, "timing": args.timing, "period_s": args.period_s,
                 "bitrate_bps": getattr(args, "bitrate", None), "drive": args.drive, "node_id": args.node_id}
    if args.scenario is None:
        return with_overrides({"name": "cli", "duration_s": DEFAULT_DURATION_S}, **overrides)
    path = Path(args.scenario)
    return with_overrides(read_scenario_file(path if path.suffix else builtin_scenario(args.scenario)), **overrides)
