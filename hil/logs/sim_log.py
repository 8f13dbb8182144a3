"""Write a simulation run (``hil.core.settings.SimResult``) to an MCAP file through ``hil.logs.mcap_log.RunLog``.

One message per control period on each topic, JSON with JSON schemas so Foxglove plots every
field; log time = the wall time the file was written at (a real time base, not 1970) plus the
simulated ``time_s``:

``/plant/truth``    the HIL log's topic and schema (``hil.logs.schemas``): reference, tip and hub
                    angle [rad], held command (Q15 raw), applied torque [N*m]; one layout fits both
``/timing``        as in the HIL log, with no lateness or round trip (null): the same layout plots both
``/sim/state``      the model state by name (the HIL log has only the modal truth frames)
``/sim/sensors``    encoder counts and strain ADC codes per gauge (``null`` on a dropout)
``/sim/controller`` the controller's state (0 INIT, 1 READY, 2 RUN, 3 FAULT) and ``telemetry()``
``/plant/change``   one record per plant-change event the plant applied (``log_plant_changes``; as in the HIL log)

Metadata records: ``sim_settings`` (``SimSettings``), ``controller_config``
(``ControllerConfig``), ``metrics`` (``RunMetrics``), beside ``RunLog``'s own ``flexlink``
record (package and protocol version).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hil.core.jsonvalue import to_json_value
from hil.core.settings import SimResult
from hil.logs.mcap_log import RunLog
from hil.logs.schemas import (
    PLANT_CHANGE_SCHEMA,
    PLANT_CHANGE_TOPIC,
    PLANT_TRUTH_SCHEMA,
    PLANT_TRUTH_TOPIC,
    TIMING_SCHEMA,
    TIMING_TOPIC,
)

STATE_TOPIC = "/sim/state"
SENSORS_TOPIC = "/sim/sensors"
CONTROLLER_TOPIC = "/sim/controller"

_NUMBER = {"type": "number"}


def _schema(title: str, properties: Mapping[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": dict(properties), "required": list(properties)}


_TIME = {"type": "number", "description": "simulated time [s]"}


def state_schema(state_names: Sequence[str]) -> dict[str, Any]:
    """Schema of ``/sim/state`` for a model with ``state_names``."""
    states = {name: {"type": "number", "description": "model state"} for name in state_names}
    return _schema("flexlink.SimState", {"time_s": _TIME, **states})


def sensors_schema(gauges: int) -> dict[str, Any]:
    """Schema of ``/sim/sensors`` for ``gauges`` strain gauges."""
    reading = {"type": ["integer", "null"]}
    strain = {f"strain_adc_{i}": reading | {"description": f"gauge {i} ADC code"} for i in range(gauges)}
    return _schema("flexlink.SimSensors", {
        "time_s": _TIME, "encoder_counts": reading | {"description": "hub encoder counts"}, **strain,
    })


def controller_schema(example: Mapping[str, Any]) -> dict[str, Any]:
    """Schema of ``/sim/controller``: the state and every telemetry key a number."""
    return _schema("flexlink.SimController", {
        "time_s": _TIME, "controller_state": {"type": "integer", "description": "0 INIT, 1 READY, 2 RUN, 3 FAULT"},
        **{key: _NUMBER for key in example},
    })


def log_plant_changes(log: RunLog, records: Sequence[Mapping[str, Any]], start_ns: int) -> None:
    """``/plant/change``: each record (``hil.core.plant.AppliedChange.record``) at ``start_ns`` + its plant time, or
    at its ``wall_s`` [s since the epoch] when it has one (a HIL plant's); the topic only when there are records."""
    if not records:
        return
    log.register_topic(PLANT_CHANGE_TOPIC, PLANT_CHANGE_SCHEMA)
    for record in records:
        values = dict(record)
        wall_s = values.pop("wall_s", None)
        stamp_ns = start_ns + round(values["time_s"] * 1e9) if wall_s is None else round(wall_s * 1e9)
        log.log(PLANT_CHANGE_TOPIC, values, stamp_ns)


def write_sim_log(result: SimResult, path: str | Path) -> Path:
    """Write ``result`` to the MCAP file ``path`` (see the module docstring); returns the path."""
    trajectory = result.trajectory
    state_names = result.plant.model.ss.state_names
    start_ns = time.time_ns()
    with RunLog(path) as log:
        log.register_topic(PLANT_TRUTH_TOPIC, PLANT_TRUTH_SCHEMA)
        log.register_topic(TIMING_TOPIC, TIMING_SCHEMA)
        log.register_topic(STATE_TOPIC, state_schema(state_names))
        log.register_topic(SENSORS_TOPIC, sensors_schema(len(result.plant.gauges)))
        log.register_topic(CONTROLLER_TOPIC, controller_schema(trajectory.telemetry[0] if trajectory.telemetry else {}))
        for k, time_s in enumerate(trajectory.time_s):
            _log_period(log, result, k, start_ns + round(time_s * 1e9), state_names)
        log_plant_changes(log, [change.record() for change in result.plant.changes_applied], start_ns)
        log.add_metadata("sim_settings", result.settings.as_dict())
        log.add_metadata("controller_config", to_json_value(dataclasses.asdict(result.controller_config)))
        log.add_metadata("metrics", to_json_value(result.metrics.as_dict()))
        log.add_metadata("verdict_basis", {"first_mode_hz": result.metrics.first_mode_hz,
                                           "torque_limit_nm": result.metrics.torque_limit_nm})
    return Path(path)


def _log_period(log: RunLog, result: SimResult, k: int, stamp_ns: int, state_names: Sequence[str]) -> None:
    t = result.trajectory
    time_s = t.time_s[k]
    log.log(PLANT_TRUTH_TOPIC, {
        "sample": k, "time_s": time_s, "reference_rad": t.reference_rad[k], "tip_rad": t.tip_rad[k],
        "hub_rad": t.hub_rad[k], "torque_q15": t.torque_q15[k], "applied_torque_nm": t.applied_torque_nm[k],
        "watchdog": False,
    }, stamp_ns)
    log.log(TIMING_TOPIC, {"sample": k, "lateness_s": None, "roundtrip_s": None, "answered": True}, stamp_ns)
    state = result.plant_states[k]
    log.log(STATE_TOPIC, {"time_s": time_s, **{name: float(v) for name, v in zip(state_names, state)}}, stamp_ns)
    strain = {f"strain_adc_{i}": code for i, code in enumerate(t.strain_adc[k])}
    log.log(SENSORS_TOPIC, {"time_s": time_s, "encoder_counts": t.encoder_counts[k], **strain}, stamp_ns)
    telemetry = to_json_value(t.telemetry[k]) if t.telemetry else {}
    log.log(CONTROLLER_TOPIC, {"time_s": time_s, "controller_state": t.state[k], **telemetry}, stamp_ns)
