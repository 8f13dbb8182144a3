"""The structs the C and Python share, from one field table: ``flexctl_status_t``, ``flexctl_gains_t``, telemetry keys.

``STATUS_FIELDS`` and ``GAIN_FIELDS`` are the only lists of these fields. From them come
``flexctl_contract.h`` (``contract_header``; the checked-in ``firmware_model/c/flexctl_contract.h``
must equal it, ``tests/firmware_model/test_c_contract.py`` compares the text and the host
compiler's ``offsetof`` of every field), the ctypes mirrors of ``c_controller``
(``status_ctypes``, ``gains_ctypes``), the status layout the emulator reads (``STATUS_STRUCT``,
the AAPCS / x86-64 natural alignment) and the telemetry of ``FixedController``, ``CController``
and the emulated controller (``telemetry``).

Regenerate the header after changing a table: ``python -m firmware_model.c_contract``.
"""

from __future__ import annotations

import ctypes
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from firmware_model.fixed import to_float

HEADER = Path(__file__).resolve().parent / "c" / "flexctl_contract.h"
"""The generated header in the C sources (copied into every bundle)."""


@dataclass(frozen=True)
class Field:
    """One struct member: name (the same in C, ctypes and the telemetry), C99 type, meaning."""

    name: str
    ctype: str
    doc: str


STATUS_FIELDS: tuple[Field, ...] = (
    Field("state", "uint8_t", "FLEXCTL_STATE_* (interface.py ControllerState)"),
    Field("fault_code", "uint8_t", "FLEXCTL_FAULT_* (interface.py FaultCode)"),
    Field("learning_enabled", "uint8_t", "1: online learning on"),
    Field("supervisor_law_active", "uint8_t", "1: the supervisor's fixed-gain fallback commands the torque"),
    Field("signal_frac_bits", "uint8_t", "S of every _qs field below"),
    Field("weight_crc32", "uint32_t", "stored CRC-32 of the weight image"),
    Field("torque_clamps", "uint32_t", "steps whose torque was clamped to the limit"),
    Field("saturations", "uint32_t", "saturated narrowing stores"),
    Field("sensor_timeouts", "uint32_t", "flexctl_sensor_timeout calls"),
    Field("faults", "uint32_t", "FAULT latches"),
    Field("learn_steps", "uint32_t", "weight updates (wraps at 2^32)"),
    Field("cost_tip_qs", "int32_t", "cost term of the tip error, Q.S"),
    Field("cost_torque_qs", "int32_t", "cost term of the torque, Q.S"),
    Field("cost_velocity_qs", "int32_t", "cost term of the hub velocity, Q.S"),
    Field("cost_strain_rate_qs", "int32_t", "cost term of the strain rate, Q.S (\"extended\" cost)"),
    Field("e_tip_qs", "int32_t", "tip error [rad], Q.S"),
    Field("v_hub_qs", "int32_t", "hub velocity estimate [rad/s], Q.S"),
    Field("dj_dtau_qs", "int32_t", "dJ/dtau of the last update, Q.S"),
    Field("tau_prev_qs", "int32_t", "last torque [N*m], Q.S"),
    Field("cost_filtered_qs", "int32_t", "supervisor: filtered cost J_f, Q.S"),
    Field("supervisor_freezes", "uint32_t", "supervisor trips (learning frozen)"),
    Field("supervisor_fallbacks", "uint32_t", "supervisor fallbacks to the good snapshot"),
    Field("supervisor_crc_mismatches", "uint32_t", "snapshot CRC mismatches (fallback to the initial weights)"),
    Field("torque_q15", "int16_t", "last torque command, Q15 of the torque limit"),
)
"""``flexctl_status_t`` in member order (``flexctl_get_status``); the counters saturate."""

GAIN_FIELDS: tuple[Field, ...] = (
    Field("half_q", "fixed_gain_t", "Q.S -> Q.S, 0.5 Q"),
    Field("half_r", "fixed_gain_t", "0.5 R"),
    Field("half_s", "fixed_gain_t", "0.5 S"),
    Field("grad_e", "fixed_gain_t", "-Q C2B"),
    Field("grad_tau", "fixed_gain_t", "R"),
    Field("grad_v", "fixed_gain_t", "kappa S C1B"),
    Field("learning_rate", "fixed_gain_t", "Q.S -> Q.M"),
    Field("blend_tip", "fixed_gain_t", "alpha (tip_blend)"),
    Field("blend_hub", "fixed_gain_t", "1 - alpha"),
    Field("half_w", "fixed_gain_t", "0.5 W (strain_rate_weight)"),
    Field("grad_w", "fixed_gain_t", "W C3B"),
)
"""``flexctl_gains_t`` in member order: the run-time gains, named as the ``FixedParams`` fields."""

RUNTIME_GAINS = tuple(f.name for f in GAIN_FIELDS)

_CTYPES = {"uint8_t": ctypes.c_uint8, "int16_t": ctypes.c_int16, "uint32_t": ctypes.c_uint32, "int32_t": ctypes.c_int32}
_STRUCT_CODES = {"uint8_t": "B", "int16_t": "h", "uint32_t": "I", "int32_t": "i"}


def _status_format() -> str:
    """The little-endian ``struct`` format of ``flexctl_status_t``: members at their natural alignment."""
    fmt, offset, align = "<", 0, 1
    for f in STATUS_FIELDS:
        size = struct.calcsize(_STRUCT_CODES[f.ctype])
        pad = -offset % size
        fmt += "x" * pad + _STRUCT_CODES[f.ctype]
        offset += pad + size
        align = max(align, size)
    return fmt + "x" * (-offset % align)


STATUS_STRUCT = struct.Struct(_status_format())
"""``flexctl_status_t`` as bytes (Cortex-M AAPCS and x86-64 SysV lay it out alike)."""


def status_from_bytes(data: bytes) -> dict[str, int]:
    """The status fields by name from ``flexctl_status_t`` bytes."""
    return dict(zip((f.name for f in STATUS_FIELDS), STATUS_STRUCT.unpack(data)))


class FixedGainC(ctypes.Structure):
    """``fixed_gain_t``: mantissa and shift (fixed.py ``FixedGain``)."""

    _fields_ = [("mant", ctypes.c_int32), ("shift", ctypes.c_uint8)]


def status_ctypes() -> type[ctypes.Structure]:
    """A ctypes mirror of ``flexctl_status_t``."""
    return type("Status", (ctypes.Structure,), {"_fields_": [(f.name, _CTYPES[f.ctype]) for f in STATUS_FIELDS]})


def gains_ctypes() -> type[ctypes.Structure]:
    """A ctypes mirror of ``flexctl_gains_t``."""
    return type("Gains", (ctypes.Structure,), {"_fields_": [(f.name, FixedGainC) for f in GAIN_FIELDS]})


def telemetry(status: Mapping[str, int], weight_norm: float) -> dict[str, float | int]:
    """The controllers' ``telemetry()``: cost J and its terms, e_tip, v_hub, torque as floats (from
    the Q.S status fields), the weight norm, then every status integer but ``tau_prev_qs``."""
    q = status["signal_frac_bits"]
    terms = [to_float(status[name], q) for name in ("cost_tip_qs", "cost_torque_qs", "cost_velocity_qs", "cost_strain_rate_qs")]
    floats = {
        "cost_j": sum(terms),
        "cost_tip": terms[0],
        "cost_torque": terms[1],
        "cost_velocity": terms[2],
        "cost_strain_rate": terms[3],
        "e_tip_rad": to_float(status["e_tip_qs"], q),
        "v_hub_rad_s": to_float(status["v_hub_qs"], q),
        "torque_nm": to_float(status["tau_prev_qs"], q),
        "cost_filtered": to_float(status["cost_filtered_qs"], q),
        "weight_norm": weight_norm,
    }
    return floats | {f.name: status[f.name] for f in STATUS_FIELDS if f.name != "tau_prev_qs"}


TELEMETRY_KEYS = tuple(telemetry({f.name: 0 for f in STATUS_FIELDS}, 0.0))
"""Every key of ``telemetry()``, in its order."""


def _members(fields: tuple[Field, ...]) -> str:
    width = max(len(f"    {f.ctype} {f.name};") for f in fields) + 1
    return "\n".join(f"{f'    {f.ctype} {f.name};':<{width}}/* {f.doc} */" for f in fields)


def contract_header() -> str:
    """``flexctl_contract.h``: the status and gains structs from the tables."""
    return f"""/*
 * flexctl_contract.h - GENERATED by firmware_model/c_contract.py from its field tables; do not
 * edit (regenerate: python -m firmware_model.c_contract). The structs the host tools read and
 * write: ctypes (c_controller.py), the emulator (cortex_m/controller.py) and the telemetry
 * (c_contract.telemetry) use the same tables.
 */
#ifndef FLEXCTL_CONTRACT_H
#define FLEXCTL_CONTRACT_H

#include <stdint.h>

#include "fixed.h"

/* Status and telemetry (flexctl_get_status; fixed_controller.py telemetry() integers). Counters saturate. */
typedef struct {{
{_members(STATUS_FIELDS)}
}} flexctl_status_t;

/*
 * The gains a host may change at run time (flexctl_set_gains): every constant derived from q, r,
 * s, c1b, c2b, learning_rate, tip_blend, strain_rate_weight and c3b (FixedParams fields of the
 * same names). The host tool quantises them (FixedParams.from_config); the controller only takes
 * the integers. flexctl_init copies them from the parameters; the step reads them from here (RAM).
 */
typedef struct {{
{_members(GAIN_FIELDS)}
}} flexctl_gains_t;

#endif /* FLEXCTL_CONTRACT_H */
"""


if __name__ == "__main__":
    HEADER.write_text(contract_header())
    print(f"wrote {HEADER}")
