"""Named values of the bus contract, made from the DBC's value tables (``flexlink.dbc``).

Every module that sends or reads a ModeCommand, ParamCommand, ParamAck, a node state or a fault code
uses these enums instead of bare integers, and every period or counter width the DBC states comes from
here, so a change of the DBC changes them everywhere.
"""

from __future__ import annotations

from enum import IntEnum

from hil.can.protocol import message


def _choices(message_name: str, signal_name: str) -> dict[str, int]:
    """The value table of one signal as ``{NAME: value}`` (names upper-cased)."""
    choices = message(message_name).get_signal_by_name(signal_name).choices or {}
    return {str(name).upper(): int(value) for value, name in choices.items()}


ModeCode = IntEnum("ModeCode", _choices("ModeCommand", "command"))
"""ModeCommand ``command``: ENABLE, DISABLE, LEARNING_ON, LEARNING_OFF, RESET, RESET_WEIGHTS."""

AckRequest = IntEnum("AckRequest", _choices("ParamAck", "request"))
"""ParamAck ``request``: PARAM_COMMAND (a ParamCommand) or RESET_WEIGHTS (a ModeCommand)."""

AckResult = IntEnum("AckResult", _choices("ParamAck", "result"))
"""ParamAck ``result``: ACCEPTED (applied), REFUSED (not in this state), INVALID (bad id or value)."""

NodeState = IntEnum("NodeState", _choices("HeartbeatController", "node_state"))
"""Heartbeat ``node_state`` and TorqueCommand/TelemetryStatus ``controller_state``: INIT, READY, RUN, FAULT."""

FaultCode = IntEnum("FaultCode", _choices("TorqueCommand", "fault_code"))
"""TorqueCommand/TelemetryStatus ``fault_code``: NONE, SENSOR_TIMEOUT, WEIGHT_CHECKSUM, NUMERIC, ENVELOPE."""

StopRequest = IntEnum("StopRequest", _choices("TorqueCommand", "stop_request"))
"""TorqueCommand ``stop_request``: NONE, STO, SS1, SS2 (the values of ``flexsim.stop_functions.StopFunction``)."""

HEARTBEAT_PERIOD_S: float = message("HeartbeatController").cycle_time / 1e3
"""HeartbeatController and HeartbeatPlant period [s] (the DBC's GenMsgCycleTime, 100 ms)."""

SYNC_COUNTER_MODULUS: int = 1 << message("GaugeFrame").get_signal_by_name("sync_counter").length
"""GaugeFrame ``sync_counter`` wraps at this (8 bits: 256); the drive's trigger count is compared mod this."""

PARAM_NAMES: dict[int, str] = {
    int(k): str(v) for k, v in message("ParamCommand").get_signal_by_name("param_id").choices.items()
}
"""ParamCommand ``param_id`` -> ``ControllerConfig`` field (the DBC's value table)."""

PARAM_SCALE: float = message("ParamCommand").get_signal_by_name("param_value").scale
"""Physical parameter value = raw ``param_value`` * PARAM_SCALE (the DBC's factor, 1e-6)."""

__all__ = ["AckRequest", "AckResult", "FaultCode", "HEARTBEAT_PERIOD_S", "ModeCode", "NodeState", "PARAM_NAMES",
           "PARAM_SCALE", "SYNC_COUNTER_MODULUS", "StopRequest"]
