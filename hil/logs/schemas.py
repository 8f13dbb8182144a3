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
  step log; sim: from the closed-loop trajectory);
- ``PLANT_CHANGE_SCHEMA``: ``/plant/change``, one record per plant-change event the plant applied (sim: from
  ``Plant.changes_applied``; HIL: from the plant node's report);
- a deploy run's drive frames (``hil.logs.drive_log``): ``dbc_message_schema`` for ``/odrive/<Message>``
  (ODrive's own DBC), ``pdo_schema`` for ``/cia402/TPDOn`` and ``/cia402/RPDOn`` (the mapped objects of the
  EDS), ``CIA402_SCHEMAS`` for ``/cia402/SDO|EMCY|Heartbeat|SYNC|NMT``, and ``DRIVE_FEEDBACK_SCHEMA`` /
  ``DRIVE_COMMAND_SCHEMA`` for the profile-free ``/drive/feedback`` and ``/drive/command``.
"""

from __future__ import annotations

from typing import Any

from flexsim.plant_change import CHANGE_FIELDS
from hil.can.protocol import message

PLANT_TRUTH_TOPIC = "/plant/truth"
TIMING_TOPIC = "/timing"
PLANT_CHANGE_TOPIC = "/plant/change"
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
    return dbc_message_schema(f"flexlink.{name}", message(name))


def dbc_message_schema(title: str, msg: Any) -> dict[str, Any]:
    """A topic of one DBC message (a cantools ``Message``): direction, bus timestamp and its signals."""
    properties: dict[str, Any] = _frame_properties()
    for signal in msg.signals:
        properties[signal.name] = _signal_schema(signal)
    required = list(properties)
    properties["out_of_range"] = {"type": "array", "items": {"type": "string"},
                                  "description": "signals outside their value table or range, or not finite "
                                                 "(logged raw, or null for NaN/Inf); absent when none"}
    return {"title": title, "type": "object", "properties": properties,
            "required": required, "additionalProperties": False}


def _frame_properties() -> dict[str, Any]:
    return {"direction": {"type": "string", "enum": list(DIRECTIONS), "description": "tx: sent by this process"},
            "timestamp_s": {"type": "number", "description": "bus timestamp [s since the epoch]"}}


def pdo_schema(title: str, variables: list[Any]) -> dict[str, Any]:
    """``/cia402/<PDO>``: one integer per mapped object (canopen ``ODVariable`` s, raw values in the object's
    unit), named ``snake_name(variable.name)``; objects mapped later are integers too."""
    properties = _frame_properties()
    for variable in variables:
        unit = f" [{variable.unit}]" if variable.unit else ""
        properties[snake_name(variable.name)] = {
            "type": "integer", "description": f"0x{variable.index:04X}:{variable.subindex:02X} {variable.name}{unit}"}
    return {"title": title, "type": "object", "properties": properties, "required": list(properties),
            "additionalProperties": {"type": "integer"}}


def snake_name(name: str) -> str:
    """An object dictionary name as a field name: ``Position actual value`` -> ``position_actual_value``."""
    return "_".join("".join(c if c.isalnum() else " " for c in name).lower().split())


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


def _object(title: str, properties: dict[str, Any], optional: tuple[str, ...] = ()) -> dict[str, Any]:
    properties = _frame_properties() | properties
    return {"title": title, "type": "object", "properties": properties,
            "required": [k for k in properties if k not in optional], "additionalProperties": False}


_INDEX = {"type": "integer", "minimum": 0, "maximum": 0xFFFF, "description": "object index"}
_SUBINDEX = {"type": "integer", "minimum": 0, "maximum": 0xFF, "description": "object subindex"}
SDO_KINDS = ("download", "download_ack", "upload_request", "upload", "abort", "other")

CIA402_SCHEMAS: dict[str, dict[str, Any]] = {
    "SDO": _object("cia402.SDO", {
        "kind": {"type": "string", "enum": list(SDO_KINDS),
                 "description": "expedited download (write) / its ack, upload (read) request / its answer, abort"},
        "index": _INDEX, "subindex": _SUBINDEX,
        "value": {"type": ["integer", "null"], "description": "the value written or read (little-endian, raw)"},
        "abort_code": {"type": ["integer", "null"], "description": "SDO abort code (CiA 301), null unless an abort"},
    }),
    "EMCY": _object("cia402.EMCY", {
        "error_code": {"type": "integer", "description": "EMCY error code (0: error reset)"},
        "error_register": {"type": "integer", "description": "error register 0x1001"},
    }),
    "Heartbeat": _object("cia402.Heartbeat", {
        "node_id": {"type": "integer", "minimum": 1, "maximum": 127},
        "nmt_state": {"type": "integer", "description": "0 boot-up, 4 stopped, 5 operational, 127 pre-operational"},
    }),
    "SYNC": _object("cia402.SYNC", {
        "counter": {"type": ["integer", "null"], "description": "CiA 301 SYNC counter 1..240 (null: empty SYNC)"},
    }),
    "NMT": _object("cia402.NMT", {
        "command": {"type": "integer", "description": "1 start, 2 stop, 128 pre-operational, 129/130 resets"},
        "node_id": {"type": "integer", "description": "addressed node (0: all)"},
    }),
}
"""``/cia402/<name>``: the CANopen frames of a deploy run other than the PDOs."""

DRIVE_FEEDBACK_SCHEMA = _object("flexlink.DriveFeedback", {
    "trigger": {"type": "integer", "description": "the feedback frame's trigger: CiA 402 SYNC counter, ODrive "
                                                   "estimates frame number (from 0)"},
    "hub_rad": {"type": "number", "description": "hub angle: drive position / gear ratio [rad]"},
    "hub_velocity_rad_s": {"type": NULLABLE_NUMBER, "description": "hub velocity [rad/s]; null: not in the feedback"},
    "torque_actual_nm": {"type": NULLABLE_NUMBER, "description": "drive's torque actual [N*m] (CiA 402 0x6077 when "
                                                                 "mapped, rated torque known); null otherwise"},
    "drive_state": {"type": "string", "description": "CiA 402 state of the statusword / ODrive Axis_State name "
                                                     "of the last heartbeat ('' before one)"},
    "drive_fault": {"type": "boolean", "description": "CiA 402 FAULT / ODrive Axis_Error != 0"},
})
"""``/drive/feedback``: one record per feedback sample of the drive (any profile)."""

DRIVE_COMMAND_SCHEMA = _object("flexlink.DriveCommand", {
    "torque_nm": {"type": NULLABLE_NUMBER, "description": "torque commanded to the drive [N*m] (at the motor); null: "
                                                          "CiA 402 rated torque not read yet"},
    "enabled": {"type": "boolean", "description": "the command lets the drive make torque (CiA 402 controlword "
                                                  "enable operation 0x0F; ODrive: any Set_Input_Torque)"},
})
"""``/drive/command``: one record per torque command frame to the drive (any profile)."""

PLANT_CHANGE_UNITS = {"tip_mass_kg": "kg", "youngs_modulus_pa": "Pa", "hub_friction_nms": "N*m*s/rad",
                      "coulomb_friction_nm": "N*m", "static_friction_nm": "N*m", "modal_damping": "-",
                      "torque_constant_scale": "delivered / commanded torque", "gauge_gain_scale": "real / nominal slope"}

PLANT_CHANGE_SCHEMA: dict[str, Any] = {
    "title": "flexlink.PlantChange", "type": "object",
    "properties": {
        "time_s": {"type": "number", "description": "plant time the change took effect [s] (a period boundary)"},
        "change": {"type": "integer", "minimum": 0, "description": "index of the scenario's [[plant_change]] entry"},
        "final": {"type": "boolean", "description": "the last step of that change (a step, or a ramp's end)"},
        "first_mode_hz": {"type": "number", "description": "first flexible natural frequency from then on [Hz]"},
        **{name: {"type": "number", "description": f"new value [{PLANT_CHANGE_UNITS[name]}]"} for name in CHANGE_FIELDS},
    },
    "required": ["time_s", "change", "final", "first_mode_hz"],
    "additionalProperties": False,
}
