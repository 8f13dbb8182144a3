"""Write a simulation run (``hil.core.settings.SimResult``) to an MCAP file through ``hil.logs.mcap_log.RunLog``.

One message per control period on each topic, stamped with the simulated time (log time =
``time_s`` in ns), JSON with JSON schemas so Foxglove plots every field:

``/sim/plant``      plant truth: reference, hub and tip angle [rad], the model state by name
``/sim/sensors``    encoder counts and strain ADC codes per gauge (``null`` on a dropout)
``/sim/torque``     command (Q15 of the torque limit), applied torque [N*m], controller state
``/sim/controller`` the controller's ``telemetry()`` (cost terms, weight norm, counters, ...)

Metadata records: ``sim_settings`` (``SimSettings``), ``controller_config``
(``ControllerConfig``), ``metrics`` (``RunMetrics``), beside ``RunLog``'s own ``flexlink``
record (package and protocol version).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hil.core.jsonvalue import to_json_value
from hil.core.settings import SimResult
from hil.logs.mcap_log import RunLog

PLANT_TOPIC = "/sim/plant"
SENSORS_TOPIC = "/sim/sensors"
TORQUE_TOPIC = "/sim/torque"
CONTROLLER_TOPIC = "/sim/controller"

_NUMBER = {"type": "number"}


def _schema(title: str, properties: Mapping[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": dict(properties), "required": list(properties)}


_TIME = {"type": "number", "description": "simulated time [s]"}


def plant_schema(state_names: Sequence[str]) -> dict[str, Any]:
    """Schema of ``/sim/plant`` for a model with ``state_names``."""
    states = {name: {"type": "number", "description": "model state"} for name in state_names}
    return _schema("flexlink.SimPlant", {
        "time_s": _TIME,
        "reference_rad": {"type": "number", "description": "desired tip angle [rad]"},
        "hub_angle_rad": {"type": "number", "description": "true hub angle [rad]"},
        "tip_angle_rad": {"type": "number", "description": "true tip angle [rad]"},
        **states,
    })


def sensors_schema(gauges: int) -> dict[str, Any]:
    """Schema of ``/sim/sensors`` for ``gauges`` strain gauges."""
    reading = {"type": ["integer", "null"]}
    strain = {f"strain_adc_{i}": reading | {"description": f"gauge {i} ADC code"} for i in range(gauges)}
    return _schema("flexlink.SimSensors", {
        "time_s": _TIME, "encoder_counts": reading | {"description": "hub encoder counts"}, **strain,
    })


TORQUE_SCHEMA = _schema("flexlink.SimTorque", {
    "time_s": _TIME,
    "torque_q15": {"type": "integer", "description": "command, Q15 fraction of the torque limit"},
    "applied_torque_nm": {"type": "number", "description": "torque held by the actuator [N*m]"},
    "controller_state": {"type": "integer", "description": "0 INIT, 1 READY, 2 RUN, 3 FAULT"},
})


def telemetry_schema(example: Mapping[str, Any]) -> dict[str, Any]:
    """Schema of ``/sim/controller``: every telemetry key a number."""
    return _schema("flexlink.SimController", {"time_s": _TIME, **{key: _NUMBER for key in example}})


def write_sim_log(result: SimResult, path: str | Path) -> Path:
    """Write ``result`` to the MCAP file ``path`` (see the module docstring); returns the path."""
    trajectory = result.trajectory
    state_names = result.plant.model.ss.state_names
    with RunLog(path) as log:
        log.register_topic(PLANT_TOPIC, plant_schema(state_names))
        log.register_topic(SENSORS_TOPIC, sensors_schema(len(result.plant.gauges)))
        log.register_topic(TORQUE_TOPIC, TORQUE_SCHEMA)
        if trajectory.telemetry:
            log.register_topic(CONTROLLER_TOPIC, telemetry_schema(trajectory.telemetry[0]))
        for k, time_s in enumerate(trajectory.time_s):
            _log_period(log, result, k, time_s, state_names)
        log.add_metadata("sim_settings", result.settings.as_dict())
        log.add_metadata("controller_config", to_json_value(dataclasses.asdict(result.controller_config)))
        log.add_metadata("metrics", to_json_value(result.metrics.as_dict()))
        log.add_metadata("verdict_basis", {"first_mode_hz": result.metrics.first_mode_hz,
                                           "torque_limit_nm": result.metrics.torque_limit_nm})
    return Path(path)


def _log_period(log: RunLog, result: SimResult, k: int, time_s: float, state_names: Sequence[str]) -> None:
    t = result.trajectory
    stamp_ns = round(time_s * 1e9)
    state = result.plant_states[k]
    log.log(PLANT_TOPIC, {
        "time_s": time_s, "reference_rad": t.reference_rad[k], "hub_angle_rad": t.hub_rad[k],
        "tip_angle_rad": t.tip_rad[k], **{name: float(v) for name, v in zip(state_names, state)},
    }, stamp_ns)
    strain = {f"strain_adc_{i}": code for i, code in enumerate(t.strain_adc[k])}
    log.log(SENSORS_TOPIC, {"time_s": time_s, "encoder_counts": t.encoder_counts[k], **strain}, stamp_ns)
    log.log(TORQUE_TOPIC, {
        "time_s": time_s, "torque_q15": t.torque_q15[k], "applied_torque_nm": t.applied_torque_nm[k],
        "controller_state": t.state[k],
    }, stamp_ns)
    if t.telemetry:
        log.log(CONTROLLER_TOPIC, {"time_s": time_s, **to_json_value(t.telemetry[k])}, stamp_ns)
