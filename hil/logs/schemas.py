"""The JSON schemas of every MCAP topic, generated from the DBC and the step-log record, with units.

One meaning per field name in every log (sim and HIL): ``time_s`` plant time [s],
``timestamp_s`` a frame's bus time [s since the epoch], ``*_rad`` angles, ``*_nm`` torques,
``torque_q15`` always the raw Q15 integer of the held command (a fraction of the torque limit
in the decoded ``/can/TorqueCommand`` is the DBC's physical value, named there by its unit).
Fields that may be missing a value are declared nullable (``["number", "null"]``). Foxglove reads
the schemas as they are: ``/can/frames`` carries the payload as base64 bytes (``contentEncoding``)
and numeric ``id`` / ``dlc``.

- ``can_frame_schema()``: ``/can/frames``;
- ``decoded_schema(name)``: ``/can/<Message>`` from the DBC (unit, value names of enums; a value outside
  its table or range is logged raw and named in ``out_of_range``, a float32 NaN/Inf as null);
- ``PLANT_TRUTH_SCHEMA``, ``TIMING_SCHEMA``: ``/plant/truth`` and ``/timing`` (HIL: from the plant's
  step log; sim: from the closed-loop trajectory).
"""

from __future__ import annotations

from typing import Any

from hil.can.protocol import message

PLANT_TRUTH_TOPIC = "/plant/truth"
TIMING_TOPIC = "/timing"
DIRECTIONS = ("rx", "tx")
NULLABLE_NUMBER = ["number", "null"]


def can_frame_schema() -> dict[str, Any]:
    """``/can/frames``: one record per frame on the bus, both directions."""
    return {
        "title": "flexlink.CanFrame", "type": "object",
        "properties": {
            "id": {"type": "integer", "minimum": 0, "maximum": 0x1FFFFFFF, "description": "arbitration id"},
            "extended": {"type": "boolean", "description": "29-bit id"},
            "dlc": {"type": "integer", "minimum": 0, "maximum": 8, "description": "data length code"},
            "data": {"type": "string", "contentEncoding": "base64", "description": "payload bytes (base64)"},
            "direction": {"type": "string", "enum": list(DIRECTIONS), "description": "tx: sent by the host"},
            "timestamp_s": {"type": "number", "description": "bus timestamp [s since the epoch]"},
        },
        "required": ["id", "extended", "dlc", "data", "direction", "timestamp_s"],
        "additionalProperties": False,
    }


def decoded_schema(name: str) -> dict[str, Any]:
    """``/can/<name>``: the message's signals with the DBC's scaling, unit, range and value names."""
    msg = message(name)
    properties: dict[str, Any] = {
        "direction": {"type": "string", "enum": list(DIRECTIONS)},
        "timestamp_s": {"type": "number", "description": "bus timestamp [s since the epoch]"},
    }
    for signal in msg.signals:
        properties[signal.name] = _signal_schema(signal)
    required = list(properties)
    properties["out_of_range"] = {"type": "array", "items": {"type": "string"},
                                  "description": "signals outside their value table or range, or not finite "
                                                 "(logged raw, or null for NaN/Inf); absent when none"}
    return {"title": f"flexlink.{name}", "type": "object", "properties": properties,
            "required": required, "additionalProperties": False}


def _signal_schema(signal: Any) -> dict[str, Any]:
    integral = not signal.is_float and float(signal.scale).is_integer() and float(signal.offset).is_integer()
    schema: dict[str, Any] = {"type": "integer" if integral else ["number", "null"] if signal.is_float else "number"}
    words = [signal.comment or signal.name]
    if signal.unit:
        words.append(f"[{signal.unit}]")
    if signal.choices:
        words.append("; " + ", ".join(f"{int(value)} {label}" for value, label in sorted(signal.choices.items())))
    schema["description"] = " ".join(words)
    return schema


PLANT_TRUTH_SCHEMA: dict[str, Any] = {
    "title": "flexlink.PlantTruth", "type": "object",
    "properties": {
        "sample": {"type": "integer", "minimum": 0, "description": "plant sample number"},
        "time_s": {"type": "number", "description": "plant time [s]"},
        "reference_rad": {"type": "number", "description": "tip setpoint [rad]"},
        "tip_rad": {"type": "number", "description": "true tip angle [rad]"},
        "hub_rad": {"type": "number", "description": "true hub angle [rad]"},
        "torque_q15": {"type": "integer", "minimum": -32768, "maximum": 32767,
                       "description": "held command, Q15 raw (fraction x 32768 of the torque limit)"},
        "applied_torque_nm": {"type": "number", "description": "torque the actuator applied [N*m]"},
        "watchdog": {"type": "boolean", "description": "the torque watchdog has tripped (zero torque)"},
    },
    "required": ["sample", "time_s", "reference_rad", "tip_rad", "hub_rad", "torque_q15", "applied_torque_nm",
                 "watchdog"],
    "additionalProperties": False,
}

TIMING_SCHEMA: dict[str, Any] = {
    "title": "flexlink.SampleTiming", "type": "object",
    "properties": {
        "sample": {"type": "integer", "minimum": 0, "description": "plant sample number"},
        "lateness_s": {"type": NULLABLE_NUMBER, "description": "start of the sample after its deadline [s]; "
                                                              "null in lock-step and in sim"},
        "roundtrip_s": {"type": NULLABLE_NUMBER, "description": "sensor frame -> torque answer [s]; null: "
                                                               "unanswered (or sim)"},
        "answered": {"type": "boolean", "description": "the sample's torque command arrived in time"},
    },
    "required": ["sample", "lateness_s", "roundtrip_s", "answered"],
    "additionalProperties": False,
}
