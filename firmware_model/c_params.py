"""The C parameters header and the configuration files of a firmware bundle.

Python is the one source of truth for every constant the C uses: ``flexctl_params.h`` is
written from ``FixedParams`` and the quantised weights of a ``FixedController``
(``params_header``); ``params_crc32`` is its identity, compiled in as ``FLEXCTL_PARAMS_CRC32``.
``config.json`` files hold a ``ControllerConfig`` (``config_to_dict`` / ``config_from_dict``).
"""

from __future__ import annotations

import dataclasses
import json
import zlib
from pathlib import Path

from firmware_model.config import FULL_STATE_MAX_STATES, ControllerConfig, FixedFormats, FrictionCompensation
from firmware_model.fixed import FixedGain
from firmware_model.fixed_controller import COLUMNS, FixedController, FixedParams
from firmware_model.friction_comp import FrictionParams
from firmware_model.observer import FixedObserverParams
from firmware_model.supervisor import SupervisorParams
from firmware_model.tables import TanhTable, TrigTable
from firmware_model.weights import Weights

MAX_GAUGES = 4
"""``FLEXCTL_MAX_GAUGES``: the per-gauge arrays of ``flexctl_params_t`` have this many entries."""


# -- configuration files --------------------------------------------------------------------
def config_to_dict(config: ControllerConfig) -> dict[str, object]:
    """A JSON-ready dict of every ``ControllerConfig`` field (formats and friction_compensation nested)."""
    d = dataclasses.asdict(config)
    d["tip_gain_rad_per_count"] = list(config.tip_gain_rad_per_count)
    d["strain_offset_counts"] = list(config.strain_offset_counts)
    return d


def config_from_dict(d: dict[str, object]) -> ControllerConfig:
    """The inverse of ``config_to_dict``; missing fields take their defaults, unknown ones are an error."""
    known = {f.name for f in dataclasses.fields(ControllerConfig)}
    unknown = set(d) - known
    if unknown:
        raise ValueError(f"unknown ControllerConfig field(s): {', '.join(sorted(unknown))}")
    d = dict(d)
    if "formats" in d:
        d["formats"] = FixedFormats(**d["formats"])
    if "friction_compensation" in d:
        d["friction_compensation"] = FrictionCompensation(**d["friction_compensation"])
    for name in ("tip_gain_rad_per_count", "strain_offset_counts", "state_observer_b", "state_observer_l_encoder", "state_weights",
                 "state_scales"):
        if name in d:
            d[name] = tuple(d[name])
    for name in ("state_observer_a", "state_observer_c", "state_observer_l"):
        if name in d:
            d[name] = tuple(tuple(row) for row in d[name])
    return ControllerConfig(**d)


def load_config_json(path: str | Path) -> ControllerConfig:
    """A ``ControllerConfig`` from a JSON object of its fields (``config_to_dict`` format)."""
    return config_from_dict(json.loads(Path(path).read_text()))


# -- generated C ----------------------------------------------------------------------------
def _gain(g: FixedGain) -> str:
    return f"{{{g.mant}, {g.shift}}}"


def _i64(v: int) -> str:
    return f"INT64_C({v})"


def wrap_initializer(items: list[str], indent: str, per_line: int) -> str:
    lines = [", ".join(items[k : k + per_line]) for k in range(0, len(items), per_line)]
    return (",\n" + indent).join(lines)


def params_fields(config: ControllerConfig) -> list[tuple[str, str, str]]:
    """``(field, C initializer, comment)`` of ``flexctl_params_t`` for ``config``, in struct order."""
    p = FixedParams.from_config(config)
    tanh = TanhTable(p.preact_frac_bits)
    trig = TrigTable(p.counts_per_rev)
    pad = MAX_GAUGES - p.gauge_count
    offsets = list(config.strain_offset_counts) + [0] * pad
    tip = [_gain(g) for g in p.tip_gain] + ["{0, 0}"] * pad
    g = {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}
    rows = [
        ("hidden_units", str(p.hidden_units), "H"),
        ("gauge_count", str(p.gauge_count), ""),
        ("tip_from_truth", str(p.tip_from_truth), f"tip_source = {config.tip_source}"),
        ("velocity_estimator", str(p.velocity_estimator), f"velocity_estimator = {config.velocity_estimator}"),
        ("extended_cost", str(p.extended_cost), f"cost = {config.cost}"),
        ("learning_enabled", str(int(config.learning_enabled)), ""),
        ("signal_frac_bits", str(p.signal_frac_bits), "S"),
        ("weight_frac_bits", str(p.weight_frac_bits), "W"),
        ("master_frac_bits", str(p.master_frac_bits), "M"),
        ("preact_frac_bits", str(p.preact_frac_bits), "P"),
        ("preact_shift", str(p.preact_shift), "W + 15 - P"),
        ("master_shift", str(p.master_shift), "M - W"),
        ("master_limit_qm", _i64(p.master_limit_qm), "INT32_MAX << (M - W)"),
        ("update_limit_qm", _i64(p.update_limit_qm), "2^47"),
        ("strain_offset_counts", "{" + ", ".join(map(str, offsets)) + "}", "counts"),
        ("rad_per_count", _gain(p.rad_per_count), f"{config.rad_per_count!r} rad/count"),
        ("tip_gain", "{" + ", ".join(tip) + "}", f"{list(config.tip_gain_rad_per_count)!r} rad/count"),
        ("inv_period_qv", str(p.inv_period_qv), f"2^8 / {config.period_s!r} s"),
        ("tustin_state_limit_qv", _i64(p.tustin_state_limit_qv), "2^60, counts/s Q.8"),
        ("velocity_counts_limit_qv", _i64(p.velocity_counts_limit_qv), "counts/s Q.8"),
    ]
    comments = {
        "rad_per_count_v": "counts/s Q.8 -> rad/s Q.S",
        "rad_per_count_dt": f"1 / {config.period_s!r} s, counts -> rad/s Q.S",
        "velocity_alpha": f"f_c = {config.velocity_filter_hz!r} Hz",
    }
    rows += [(name, _gain(g[name]), text) for name, text in comments.items()]
    rows.append(("observer_error_limit_qp", _i64(p.observer_error_limit_qp), "2^39, counts Q.16"))
    comments = {
        "observer_period": "T, counts/s Q.8 -> counts Q.16",
        "observer_g1": f"2 (1 - r), f_o = {config.velocity_observer_hz!r} Hz",
        "observer_g2": "(1 - r)^2 / T, counts Q.16 -> counts/s Q.8",
        "strain_rate_norm": f"1 / (T * {config.strain_rate_scale_counts_s!r} counts/s), counts -> Q.S",
    }
    rows += [(name, _gain(g[name]), text) for name, text in comments.items()]
    rows += [
        ("envelope_counts", _i64(p.envelope_counts), f"{config.envelope_hub_angle_rad!r} rad"),
        ("envelope_velocity_qs", _i64(p.envelope_velocity_qs), f"{config.envelope_hub_velocity_rad_s!r} rad/s"),
        ("envelope_strain_counts", str(p.envelope_strain_counts), "counts"),
    ]
    comments = {
        "in_velocity": f"1 / {config.velocity_scale_rad_s!r} rad/s",
        "in_strain": f"1 / {config.strain_scale_counts!r} counts",
        "in_strain_rate": f"1 / (T * {config.strain_rate_scale_counts_s!r} counts/s)",
        "in_error": f"1 / {config.error_scale_rad!r} rad",
        "torque_nm": f"{config.torque_limit_nm!r} N*m",
        "half_q": f"0.5 * q, q = {config.q!r}",
        "half_r": f"0.5 * r, r = {config.r!r}",
        "half_s": f"0.5 * s, s = {config.s!r}",
        "grad_e": f"-q * c2b, c2b = {config.c2b!r}",
        "grad_tau": "r",
        "grad_v": f"velocity_weight = {config.velocity_weight}, c1b = {config.c1b!r}",
        "blend_tip": f"tip_blend = {config.tip_blend!r}",
        "blend_hub": "1 - tip_blend",
        "half_w": f"0.5 * strain_rate_weight, W = {config.strain_rate_weight!r}",
        "grad_w": f"strain_rate_weight * c3b, c3b = {config.c3b!r}",
        "delta_limit": "torque_limit_nm",
        "learning_rate": f"{config.learning_rate!r}",
    }
    rows += [(name, _gain(g[name]), text) for name, text in comments.items()]
    rows += [
        ("tanh", f"{{{tanh.frac_shift}, {tanh.frac_mask}, {tanh.limit}}}", "frac_shift, frac_mask, limit"),
        ("trig", f"{{{trig.counts_per_rev}, {_gain(trig.phase_gain)}}}", "counts_per_rev, phase_gain"),
        friction_field(config),
        _supervisor_row(config),
    ]
    if config.full_state_cost:  # other costs leave the member zero (count 0): their headers are unchanged
        rows.append(full_state_field(config))
    return rows


def full_state_field(config: ControllerConfig) -> tuple[str, str, str]:
    """The ``full_state`` member of ``flexctl_params_t`` (``flexctl_state_params_t``, ``FixedObserverParams``
    padded to ``FLEXCTL_MAX_STATES`` states and ``FLEXCTL_MAX_GAUGES`` gauges)."""
    o = FixedObserverParams.from_config(config)
    n = len(o.g)

    def vector(gains: tuple[FixedGain, ...], size: int) -> str:
        return "{" + ", ".join([_gain(g) for g in gains] + ["{0, 0}"] * (size - len(gains))) + "}"

    def matrix(rows: tuple[tuple[FixedGain, ...], ...], size: int) -> str:
        padded = [vector(row, size) for row in rows] + [vector((), size)] * (FULL_STATE_MAX_STATES - len(rows))
        return "{" + ", ".join(padded) + "}"

    m = FULL_STATE_MAX_STATES
    value = ("{" + ", ".join((str(n), matrix(o.f, m), vector(o.g, m), vector(o.l_hub, m), matrix(o.l_strain, MAX_GAUGES),
                              vector(o.inputs, m), vector(o.half_w, m), vector(o.grad, m), matrix(o.f_enc, m),
                              vector(o.g_enc, m), vector(o.l_enc, m))) + "}")
    return "full_state", value, f"cost = full-state, {n} observer states"


def friction_field(config: ControllerConfig) -> tuple[str, str, str]:
    """The ``friction`` member of ``flexctl_params_t`` (``flexctl_friction_params_t``, ``FrictionParams`` order)."""
    f = FrictionParams.from_config(config)
    fc = config.friction_compensation
    values = (str(f.enabled), str(f.coulomb_q15), str(f.stribeck_q15), _gain(f.inv_stribeck), _gain(f.velocity_ramp),
              _gain(f.error_ramp), str(f.beam_direction), _gain(f.beam_gain), _gain(f.torque_ramp))
    comment = (f"{'on' if fc.enabled else 'off'}: Tc {fc.coulomb_nm!r}, Ts {fc.static_nm!r} N*m, ws "
               f"{fc.stribeck_velocity_rad_s!r} rad/s, dv {fc.velocity_deadband_rad_s!r} rad/s, de {fc.error_deadband_rad!r} rad")
    if f.beam_direction:
        comment += (f", standstill from the beam: k {fc.deflection_gain_nm_per_rad!r} N*m/rad, "
                    f"dtau {fc.torque_deadband_nm!r} N*m")
    return ("friction", "{" + ", ".join(values) + "}", comment)
def _supervisor_row(config: ControllerConfig) -> tuple[str, str, str]:
    """The ``supervisor`` member (``flexctl_supervisor_params_t``, ``SupervisorParams`` order)."""
    sp = SupervisorParams.from_config(config)
    value = (f"{{{sp.enabled}, {sp.norm_shift}, {_i64(sp.norm_sq_limit)}, {_gain(sp.cost_alpha)}, "
             f"{_i64(sp.cost_rise_limit_qs)}, {sp.snapshot_steps}u, {sp.fixed_gain}, {_gain(sp.law_kp)}, "
             f"{_gain(sp.law_kd)}, {_gain(sp.law_ks)}}}")
    text = (f"norm <= {config.supervisor_weight_norm_max!r}, rise <= {config.supervisor_cost_rise_max!r}, "
            f"tau {config.supervisor_cost_tau_s!r} s, snapshot {config.supervisor_snapshot_s!r} s, "
            f"fallback {config.supervisor_fallback}")
    return "supervisor", value, text


def params_crc32(config: ControllerConfig) -> int:
    """CRC-32 (zlib) of the generated ``FLEXCTL_PARAMS_INIT`` fields (``field = value`` lines, comments
    left out): compiled into the library as ``FLEXCTL_PARAMS_CRC32`` so that a wrapper can tell
    whether a library was built from exactly its configuration's constants."""
    text = "\n".join(f"{name} = {value}" for name, value, _ in params_fields(config))
    return zlib.crc32(text.encode())


def master_weights_qm(config: ControllerConfig, weights: Weights | None) -> tuple[list[int], list[int]]:
    """The master weights (Q.M) the Python model quantises ``weights`` to (None: initial weights)."""
    model = FixedController(config, weights)
    return list(model.m_hidden_qm), list(model.m_output_qm)


def params_header(config: ControllerConfig, weights: Weights | None = None, encoder_zero_counts: int = 0) -> str:
    """``flexctl_params.h``: ``FLEXCTL_PARAMS_INIT`` and ``FLEXCTL_WEIGHTS_INIT`` for ``config``, and
    ``FLEXCTL_PARAMS_ENCODER_ZERO_COUNTS``: the calibration's encoder zero (a settings file's ``[calibration]``), which
    the firmware subtracts from the encoder's counts before the controller steps (``flexlink_app.c``; not a
    controller constant, so outside ``FLEXCTL_PARAMS_INIT`` and its CRC)."""
    if isinstance(encoder_zero_counts, bool) or not -(2**31) <= encoder_zero_counts <= 2**31 - 1:
        raise ValueError(f"encoder_zero_counts = {encoder_zero_counts!r} is not allowed; allowed an integer "
                         f"{-(2**31)} <= encoder_zero_counts <= {2**31 - 1}")
    h = config.hidden_units
    hidden, output = master_weights_qm(config, weights)
    crc = FixedController(config, weights).weight_crc32
    fields = params_fields(config)
    width = max(len(f) for f, _, _ in fields)
    body = " \\\n".join(f"    .{f:<{width}} = {v}, /* {c} */" for f, v, c in fields)
    rows = [
        "{" + ", ".join(_i64(v) for v in hidden[j * COLUMNS : (j + 1) * COLUMNS]) + "}" for j in range(h)
    ]
    hidden_init = " \\\n        ".join(r.strip("{}") + "," for r in rows)
    output_init = wrap_initializer([_i64(v) for v in output], "        ", 4).replace("\n", " \\\n")
    source = "initial weights (weight_seed = %d)" % config.weight_seed if weights is None else "the given weights"
    return f"""/*
 * flexctl_params.h - GENERATED by firmware_model/c_params.py; do not edit.
 *
 * Every constant of the controller for one ControllerConfig, quantised by the Python model
 * (FixedParams.from_config) so that C and Python share one source of truth, and the master
 * weights: {source}, CRC-32 0x{crc:08X}.
 * Config: period {config.period_s!r} s, torque limit {config.torque_limit_nm!r} N*m,
 * {config.encoder_counts_per_rev} counts/rev, {config.gauge_count} gauge(s), {h} hidden units,
 * formats W={config.formats.weight_frac_bits} M={config.formats.master_frac_bits} S={config.formats.signal_frac_bits} P={config.formats.preact_frac_bits}.
 */
#ifndef FLEXCTL_PARAMS_H
#define FLEXCTL_PARAMS_H

#include <stdint.h>

#include "flexctl.h"

#define FLEXCTL_PARAMS_HIDDEN_UNITS {h}
#define FLEXCTL_PARAMS_GAUGE_COUNT {config.gauge_count}
#define FLEXCTL_PARAMS_WEIGHT_CRC32 0x{crc:08X}u
#define FLEXCTL_PARAMS_CRC32 0x{params_crc32(config):08X}u /* CRC-32 of the FLEXCTL_PARAMS_INIT fields (c_params.params_crc32) */
#define FLEXCTL_PARAMS_PERIOD_US {round(config.period_s * 1e6)}u
#define FLEXCTL_PARAMS_ENCODER_ZERO_COUNTS ({_i64(encoder_zero_counts)}) /* the calibration's encoder zero [counts] */

#if FLEXCTL_MAX_HIDDEN < FLEXCTL_PARAMS_HIDDEN_UNITS
#error "FLEXCTL_MAX_HIDDEN is smaller than the configured hidden units"
#endif

/* const flexctl_params_t params = FLEXCTL_PARAMS_INIT; */
#define FLEXCTL_PARAMS_INIT {{ \\
{body} \\
}}

/* const flexctl_weights_t weights = FLEXCTL_WEIGHTS_INIT; (Q.M masters, M = {config.formats.master_frac_bits}) */
#define FLEXCTL_WEIGHTS_INIT {{ \\
    .hidden_qm = {{ \\
        {hidden_init} \\
    }}, \\
    .output_qm = {{ \\
        {output_init} \\
    }}, \\
}}

#endif /* FLEXCTL_PARAMS_H */
"""
