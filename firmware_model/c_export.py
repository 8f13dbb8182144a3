"""Generate the C firmware bundle: parameters header, tables, CAN code, golden vectors.

Python is the one source of truth for every constant the C uses: the parameters header
(``flexctl_params.h``) is written from ``FixedParams`` and the quantised weights of a
``FixedController``, the table entries (``flexctl_tables.c``) from ``firmware_model.tables``,
and the CAN pack/unpack code (``flexlink_can.[ch]``) from the DBC with cantools. The
hand-written sources live in ``firmware_model/c/`` and are copied next to the generated
ones, with ``config.mk`` telling the Makefile the storage size.

Golden vectors (``*.golden``, little-endian, read by ``golden_runner.c``):
  header   ``GOLDEN_HEADER``: magic ``FLXG``, version, steps, gauges, hidden units,
           checkpoint interval, CRC-32 of the initial weights.
  record   per step: op (``GoldenOp``, applied before the step), encoder, setpoint, tip
           truth (int32), strain ADC (int16 x gauges); expected torque_q15 (int16), state
           (uint8), weight CRC-32 (uint32).
  checkpoint after every ``interval``-th step and after the last: fault code, learning
           flag, the five counters, the six Q.S telemetry integers (uint32/int32) and
           every master weight (int64).

This module never imports ``hil`` or ``flexsim``: callers pass the DBC path.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import shutil
import struct
import subprocess
import zlib
from collections.abc import Iterator
from enum import IntEnum
from pathlib import Path
from typing import NamedTuple

import numpy as np

from firmware_model.config import ControllerConfig, FixedFormats
from firmware_model.fixed import FixedGain
from firmware_model.fixed_controller import COLUMNS, FixedController, FixedParams
from firmware_model.interface import Measurement
from firmware_model.tables import Crc32, TanhTable, TrigTable
from firmware_model.weights import Weights

C_DIR = Path(__file__).resolve().parent / "c"
"""The hand-written C sources (copied into every bundle)."""

MAX_GAUGES = 4
GOLDEN_MAGIC = b"FLXG"
GOLDEN_VERSION = 1
GOLDEN_HEADER = struct.Struct("<4sIIIIII")
GOLDEN_CHECKPOINT_WORDS = "<BBIIIIIiiiiii"
GOLDEN_EXPECTED = struct.Struct("<hBI")
CAN_NODE = "Controller"
CAN_BASENAME = "flexlink_can"


class GoldenOp(IntEnum):
    """Mode command applied before a golden step (``golden_runner.c`` has the same numbers)."""

    NONE = 0
    ARM = 1
    ENABLE = 2
    DISABLE = 3
    RESET = 4
    SENSOR_TIMEOUT = 5
    LEARNING_ON = 6
    LEARNING_OFF = 7
    CORRUPT = 8  # flip bit 0 of master hidden weight 0 (a second flip repairs it)
    RESTORE_WEIGHTS = 9  # load the weights the controller was built with


# -- configuration files --------------------------------------------------------------------
def config_to_dict(config: ControllerConfig) -> dict[str, object]:
    """A JSON-ready dict of every ``ControllerConfig`` field (formats nested)."""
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
    for name in ("tip_gain_rad_per_count", "strain_offset_counts"):
        if name in d:
            d[name] = tuple(d[name])
    return ControllerConfig(**d)


def load_config_json(path: str | Path) -> ControllerConfig:
    """A ``ControllerConfig`` from a JSON object of its fields (``config_to_dict`` format)."""
    return config_from_dict(json.loads(Path(path).read_text()))


# -- generated C ----------------------------------------------------------------------------
def _gain(g: FixedGain) -> str:
    return f"{{{g.mant}, {g.shift}}}"


def _i64(v: int) -> str:
    return f"INT64_C({v})"


def _wrap(items: list[str], indent: str, per_line: int) -> str:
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
    ]
    return rows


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


def params_header(config: ControllerConfig, weights: Weights | None = None) -> str:
    """``flexctl_params.h``: ``FLEXCTL_PARAMS_INIT`` and ``FLEXCTL_WEIGHTS_INIT`` for ``config``."""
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
    output_init = _wrap([_i64(v) for v in output], "        ", 4).replace("\n", " \\\n")
    source = "initial weights (weight_seed = %d)" % config.weight_seed if weights is None else "the given weights"
    return f"""/*
 * flexctl_params.h - GENERATED by firmware_model/c_export.py; do not edit.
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
#define FLEXCTL_PARAMS_CRC32 0x{params_crc32(config):08X}u /* CRC-32 of the FLEXCTL_PARAMS_INIT fields (c_export.params_crc32) */
#define FLEXCTL_PARAMS_PERIOD_US {round(config.period_s * 1e6)}u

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


def tables_source() -> str:
    """``flexctl_tables.c``: the tanh, sine and CRC-32 table entries from ``firmware_model.tables``."""
    tanh = TanhTable(16).values_q30  # the entries do not depend on P (only the indexing does)
    sine = TrigTable(4).values_q30  # nor on the encoder resolution

    def body(values: list[str]) -> str:
        return "    " + _wrap(values, "    ", 8)

    crc_rows = ",\n".join("  {\n" + body([f"0x{v:08X}u" for v in t]) + "\n  }" for t in crc32_slicing_tables())

    return f"""/*
 * flexctl_tables.c - GENERATED by firmware_model/c_export.py from firmware_model/tables.py;
 * do not edit. Q1.30 tanh(i / 128) and sin(2 pi i / 1024), i = 0..1024; CRC-32 (0xEDB88320)
 * slicing-by-4 tables (crc32_table[0] is the byte table).
 */
#include "tables.h"

const int32_t tanh_values_q30[TANH_SEGMENTS + 1] = {{
{body([str(v) for v in tanh])}
}};

const int32_t sine_values_q30[(1 << SINE_SEGMENTS_LOG2) + 1] = {{
{body([str(v) for v in sine])}
}};

const uint32_t crc32_table[4][256] = {{
{crc_rows}
}};
"""


def crc32_slicing_tables() -> list[list[int]]:
    """The slicing-by-4 CRC-32 tables: ``[0]`` is ``Crc32().table``, ``[k][n] = ([k-1][n] >> 8) ^ [0][[k-1][n] & 0xFF]``."""
    t0 = Crc32().table
    tables = [t0]
    for _ in range(3):
        prev = tables[-1]
        tables.append([(v >> 8) ^ t0[v & 0xFF] for v in prev])
    return tables


def can_sources(dbc_path: str | Path) -> tuple[str, str]:
    """``flexlink_can.h`` / ``.c``: integer pack/unpack of the controller's frames (cantools, no float)."""
    import cantools  # only the export needs it
    from cantools.database.can.c_source import generate

    db = cantools.database.load_file(str(dbc_path))
    header, source, _, _ = generate(
        db,
        CAN_BASENAME,
        f"{CAN_BASENAME}.h",
        f"{CAN_BASENAME}.c",
        f"{CAN_BASENAME}_fuzzer.c",
        floating_point_numbers=False,
        node_name=CAN_NODE,
    )
    # cantools also emits is_in_phys_range(double) helpers for every signal; the firmware has no
    # floating point, so they are dropped (the integer is_in_range checks stay).
    header = _PHYS_RANGE_DECL.sub("", header)
    source = _PHYS_RANGE_DEF.sub("", source)
    # cantools stamps the generation time into both files; drop it so an export is reproducible
    header, source = (_GENERATED_AT.sub(r"\1.", text) for text in (header, source))
    if re.search(r"\b(double|float)\b", header + source):
        raise RuntimeError("cantools generated floating-point code the firmware cannot use")
    return header, source


_GENERATED_AT = re.compile(r"(generated by cantools version \S+) [A-Z][a-z]{2} [A-Z][a-z]{2} .*?\d{4}\.")
_PHYS_RANGE_DECL = re.compile(r"/\*\*(?:(?!\*/).)*?\*/\nbool \w+_is_in_phys_range\(double value\);\n\n?", re.S)
_PHYS_RANGE_DEF = re.compile(r"bool \w+_is_in_phys_range\(double value\)\n\{\n[^}]*\}\n\n?")


def config_mk(config: ControllerConfig) -> str:
    """``config.mk``: the storage size the Makefile compiles for."""
    return f"# GENERATED by firmware_model/c_export.py\nMAX_HIDDEN = {config.hidden_units}\n"


def write_generated(out: Path, config: ControllerConfig, weights: Weights | None, dbc_path: Path | None) -> list[Path]:
    """Copy the C sources and write the generated files into ``out``; returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for src in sorted(C_DIR.iterdir()):
        if src.suffix in (".c", ".h", ".md") or src.name == "Makefile":
            shutil.copy2(src, out / src.name)
            written.append(out / src.name)
    files = {
        "flexctl_params.h": params_header(config, weights),
        "flexctl_tables.c": tables_source(),
        "config.mk": config_mk(config),
        "config.json": json.dumps(config_to_dict(config), indent=2) + "\n",
    }
    if dbc_path is not None:
        files[f"{CAN_BASENAME}.h"], files[f"{CAN_BASENAME}.c"] = can_sources(dbc_path)
    for name, text in files.items():
        (out / name).write_text(text)
        written.append(out / name)
    return written


def export_bundle(
    out: str | Path,
    config: ControllerConfig,
    weights: Weights | None,
    dbc_path: str | Path,
    golden_steps: int = 2000,
    golden_seed: int = 1,
) -> list[Path]:
    """The self-contained firmware bundle in ``out`` (sources, generated files, golden vectors)."""
    out = Path(out)
    written = write_generated(out, config, weights, Path(dbc_path))
    if golden_steps:
        path = out / "golden.bin"
        write_golden(path, config, weights, golden_steps, golden_seed)
        written.append(path)
    return written


# -- host build -----------------------------------------------------------------------------
HOST_LIBRARY = "libflexctl.so"
GOLDEN_RUNNER = "golden_runner"


def build_host(
    config: ControllerConfig,
    build_root: str | Path,
    extra_cflags: str = "",
    cc: str = "gcc",
) -> Path:
    """Generate and ``make host`` into a directory keyed by the inputs; returns that directory.

    The directory holds ``libflexctl.so`` and ``golden_runner``; an existing build with the
    same sources, configuration and flags is reused.
    """
    key = hashlib.sha256()
    for src in sorted(C_DIR.iterdir()):
        if src.is_file():
            key.update(src.name.encode() + src.read_bytes())
    key.update(json.dumps(config_to_dict(config), sort_keys=True).encode())
    key.update(extra_cflags.encode() + cc.encode())
    out = Path(build_root) / key.hexdigest()[:16]
    if (out / HOST_LIBRARY).exists() and (out / GOLDEN_RUNNER).exists():
        return out
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    write_generated(tmp, config, None, None)
    result = subprocess.run(
        ["make", "-C", str(tmp), "host", f"CC={cc}", f"EXTRA_CFLAGS={extra_cflags}"],
        capture_output=True,
        text=True,
    )
    if result.returncode != 0:
        raise RuntimeError(f"make host failed in {tmp}:\n{result.stdout}\n{result.stderr}")
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


# -- golden vectors -------------------------------------------------------------------------
class GoldenStep(NamedTuple):
    """One golden record: the op and measurement given, the outputs expected."""

    op: int
    encoder_counts: int
    setpoint_counts: int
    tip_truth_counts: int
    strain_adc: tuple[int, ...]
    torque_q15: int
    state: int
    weight_crc32: int


def record_struct(gauges: int) -> struct.Struct:
    """The packed layout of one golden record for ``gauges`` strain gauges."""
    return struct.Struct(f"<Biii{gauges}hhBI")


def checkpoint_struct(hidden_units: int) -> struct.Struct:
    """The packed layout of one checkpoint for ``hidden_units``."""
    return struct.Struct(GOLDEN_CHECKPOINT_WORDS + f"{hidden_units * COLUMNS + hidden_units + 1}q")


def checkpoint_values(model) -> tuple[int, ...]:
    """The checkpoint fields of a controller with ``telemetry()`` and ``master_weights()``."""
    t = model.telemetry()
    hidden, output = model.master_weights()
    return (
        t["fault_code"],
        t["learning_enabled"],
        t["torque_clamps"],
        t["saturations"],
        t["sensor_timeouts"],
        t["faults"],
        t["learn_steps"],
        t["cost_tip_qs"],
        t["cost_torque_qs"],
        t["cost_velocity_qs"],
        t["e_tip_qs"],
        t["v_hub_qs"],
        t["dj_dtau_qs"],
        *hidden,
        *output,
    )


def apply_op(model, op: int) -> None:
    """Apply a ``GoldenOp`` to a controller (``corrupt_weight`` for CORRUPT)."""
    if op == GoldenOp.ARM:
        model.arm()
    elif op == GoldenOp.ENABLE:
        model.enable()
    elif op == GoldenOp.DISABLE:
        model.disable()
    elif op == GoldenOp.RESET:
        model.reset()
    elif op == GoldenOp.SENSOR_TIMEOUT:
        model.on_sensor_timeout()
    elif op == GoldenOp.LEARNING_ON:
        model.set_learning(True)
    elif op == GoldenOp.LEARNING_OFF:
        model.set_learning(False)
    elif op == GoldenOp.CORRUPT:
        model.corrupt_weight()
    elif op == GoldenOp.RESTORE_WEIGHTS:
        model.restore_initial_weights()


class _PythonModel:
    """``FixedController`` with the two extras the golden format needs (masters, corruption)."""

    def __init__(self, config: ControllerConfig, weights: Weights | None) -> None:
        self.model = FixedController(config, weights)
        self.initial = self.model.weights

    def __getattr__(self, name: str):
        return getattr(self.model, name)

    def master_weights(self) -> tuple[list[int], list[int]]:
        return list(self.model.m_hidden_qm), list(self.model.m_output_qm)

    def corrupt_weight(self) -> None:
        self.model.m_hidden_qm[0] ^= 1

    def restore_initial_weights(self) -> None:
        self.model.set_weights(self.initial)


def scenario(config: ControllerConfig, steps: int, seed: int) -> Iterator[tuple[int, Measurement]]:
    """A seeded test drive: ``(op, measurement)`` per step; ``send(torque_q15)`` closes the loop.

    Segments of 100..1500 steps, each one of: tracking setpoint steps on a toy plant
    (a damped spring-mass hub with a lightly damped strain mode, torque from the controller),
    uniformly random integers over the full measurement ranges, or extreme values that
    saturate inputs and the torque. A segment starts by restoring the initial weights
    (70 %; saturated learning freezes tanh units for good) and sets learning on (80 % when
    tracking, else 30 %). Mode commands are sprinkled in: disable/enable, learning off/on,
    sensor timeout + reset, weight corruption + repair + reset.
    """
    rng = np.random.default_rng(seed)
    g = config.gauge_count
    n = config.encoder_counts_per_rev
    offsets = config.strain_offset_counts
    op_queue: list[int] = [int(GoldenOp.ARM), int(GoldenOp.ENABLE)]
    hub = vel = 0.0
    strain = strain_vel = 0.0
    k = 0
    torque = 0
    while k < steps:
        kind = rng.choice(["track", "track", "random", "extreme"])
        length = int(rng.integers(100, 1500))
        setpoint = int(rng.integers(-n // 40, n // 40))
        accel = float(rng.uniform(2.0, 20.0))  # rad/s^2 at full torque
        if rng.random() < 0.7:
            op_queue.append(int(GoldenOp.RESTORE_WEIGHTS))
        if kind != "track":
            op_queue += [int(GoldenOp.RESET), int(GoldenOp.ENABLE)]
        learn = rng.random() < (0.8 if kind == "track" else 0.3)
        op_queue.append(int(GoldenOp.LEARNING_ON if learn else GoldenOp.LEARNING_OFF))
        for _ in range(min(length, steps - k)):
            if kind == "track":
                if rng.random() < 0.004:
                    setpoint = int(rng.integers(-n // 40, n // 40))
                u = torque / 32768.0
                spring = 40.0 * (hub - setpoint * 0.5)
                vel += config.period_s * (accel * u * n / 6.283 - 4.0 * vel - spring) + rng.normal(0.0, 2.0)
                hub += config.period_s * vel
                strain_vel += config.period_s * (-400.0 * strain - 4.0 * strain_vel + 3e4 * u)
                strain += config.period_s * strain_vel
                enc = int(np.clip(round(hub), -(2**31), 2**31 - 1))
                adc = tuple(
                    int(np.clip(round(offsets[i] + strain * (i + 1) + rng.normal(0.0, 3.0)), -32768, 32767))
                    for i in range(g)
                )
                truth = int(np.clip(enc + round(strain * 0.5), -(2**31), 2**31 - 1))
            elif kind == "random":
                wide = rng.random() < 0.2
                span = 2**31 if wide else n // 16
                enc = int(rng.integers(-span, span))
                setpoint = int(rng.integers(-span, span))
                truth = int(rng.integers(-span, span))
                adc = tuple(int(v) for v in rng.integers(-32768, 32768, size=g))
            else:
                lim = [-(2**31), 2**31 - 1]
                enc = lim[int(rng.integers(0, 2))] if rng.random() < 0.5 else int(rng.integers(-(2**20), 2**20))
                setpoint = lim[int(rng.integers(0, 2))]
                truth = lim[int(rng.integers(0, 2))]
                adc = tuple(int(rng.choice([-32768, 32767, 0])) for _ in range(g))
            r = rng.random()
            if r < 0.002:
                op_queue += [int(GoldenOp.DISABLE)] + [int(GoldenOp.NONE)] * 5 + [int(GoldenOp.ENABLE)]
            elif r < 0.004:
                op_queue += [int(GoldenOp.LEARNING_OFF)] + [int(GoldenOp.NONE)] * 20 + [int(GoldenOp.LEARNING_ON)]
            elif r < 0.005:
                op_queue += [int(GoldenOp.SENSOR_TIMEOUT)] + [int(GoldenOp.NONE)] * 3
                op_queue += [int(GoldenOp.RESET), int(GoldenOp.NONE), int(GoldenOp.ENABLE)]
            elif r < 0.0055:
                op_queue += [int(GoldenOp.CORRUPT)] + [int(GoldenOp.NONE)] * 3 + [int(GoldenOp.CORRUPT)]
                op_queue += [int(GoldenOp.RESET), int(GoldenOp.ENABLE)]
            op = op_queue.pop(0) if op_queue else int(GoldenOp.NONE)
            m = Measurement(enc, adc, setpoint, truth if config.tip_source == "truth" else None)
            torque = yield op, m
            k += 1


EXCURSION_KINDS = ("angle", "velocity", "strain")


def _overlay(config: ControllerConfig, steps: int, seed: int, excursion, gap: tuple[int, int]):
    """``scenario`` with measurement excursions laid over it (the inner scenario keeps running).

    Every ``gap`` (min, max) steps ``excursion(rng, m, j)`` replaces the measurement for a
    stretch whose length it returns on ``j = -1``. The inner scenario's ops within the stretch are
    deferred (no reset interrupts it); after it, they and then RESET and ENABLE are given on the
    next steps whose own op is NONE (so no op of the inner scenario is lost).
    """
    inner = scenario(config, steps, seed)
    rng = np.random.default_rng(seed + 1_000_003)
    item = next(inner)
    pending: list[int] = []
    start = int(rng.integers(*gap))
    length = 0
    k = 0
    while True:
        op, m = item
        if k == start:
            length = excursion(rng, m, -1)
        if start <= k < start + length:
            m = excursion(rng, m, k - start)
            if op != GoldenOp.NONE:
                pending.append(op)
                op = int(GoldenOp.NONE)
            if k + 1 == start + length:
                pending += [int(GoldenOp.RESET), int(GoldenOp.ENABLE)]
                start = k + 1 + int(rng.integers(*gap))
        elif op == GoldenOp.NONE and pending:
            op = pending.pop(0)
        torque = yield op, m
        k += 1
        if k == steps:
            return
        item = inner.send(torque)


def excursion_scenario(config: ControllerConfig, steps: int, seed: int) -> Iterator[tuple[int, Measurement]]:
    """``scenario`` with a diverging measurement every 300..900 steps (30..400 steps long), then reset.

    Kinds: "angle" (the encoder runs away exponentially from where it was), "velocity" (it
    accelerates at a constant rate), "strain" (every gauge oscillates with an exponentially
    growing amplitude): what a run that blows up feeds the controller (the envelope trips).
    """
    state: dict[str, object] = {}

    def excursion(rng, m: Measurement, j: int):
        if j < 0:
            state.update(kind=str(rng.choice(EXCURSION_KINDS)), base=m.encoder_counts, adc=m.strain_adc,
                         rate=float(rng.uniform(1.02, 1.08)), sign=int(rng.choice([-1, 1])))
            return int(rng.integers(30, 400))
        kind, base, rate, sign = state["kind"], state["base"], state["rate"], state["sign"]
        enc = base
        adc = state["adc"]
        if kind == "angle":
            enc = base + sign * int(min(rate**j, 2.0**30))
        elif kind == "velocity":
            enc = base + sign * min(j * j * 32, 2**30)
        else:
            amp = min(10.0 * rate**j, 40000.0)
            adc = tuple(int(np.clip(a + amp * math.sin(0.9 * j + i), -32768, 32767)) for i, a in enumerate(adc))
        enc = int(np.clip(enc, -(2**31), 2**31 - 1))
        return Measurement(enc, adc, m.setpoint_counts, m.tip_truth_counts)

    return _overlay(config, steps, seed, excursion, (300, 900))


def nyquist_scenario(config: ControllerConfig, steps: int, seed: int) -> Iterator[tuple[int, Measurement]]:
    """``scenario`` with stretches of 9,000..12,000 steps of an encoder alternating between the int32
    extremes (and strain between the int16 extremes) at Nyquist: drives the Tustin state into its
    +-2**60 saturation (at T = 8 ms after about 8,200 steps)."""

    def excursion(rng, m: Measurement, j: int):
        if j < 0:
            return int(rng.integers(9000, 12000))
        hi = j % 2 == 0
        adc = tuple(32767 if hi else -32768 for _ in m.strain_adc)
        return Measurement(2**31 - 1 if hi else -(2**31), adc, m.setpoint_counts, m.tip_truth_counts)

    return _overlay(config, steps, seed, excursion, (200, 1000))


def run_golden(model, config: ControllerConfig, steps: int, seed: int, interval: int = 500, source=scenario):
    """Drive ``model`` through ``source`` (a ``scenario``-like generator); yields each
    ``GoldenStep`` and the checkpoint tuples."""
    gen = source(config, steps, seed)
    item = next(gen)
    for k in range(steps):
        op, m = item
        apply_op(model, op)
        cmd = model.step(m)
        truth = m.tip_truth_counts if m.tip_truth_counts is not None else 0
        yield GoldenStep(
            op, m.encoder_counts, m.setpoint_counts, truth, tuple(m.strain_adc),
            cmd.torque_q15, int(cmd.state), model.telemetry()["weight_crc32"],
        )
        if (k + 1) % interval == 0 or k + 1 == steps:
            yield checkpoint_values(model)
        if k + 1 < steps:
            item = gen.send(cmd.torque_q15)


def golden_bytes(
    config: ControllerConfig, weights: Weights | None, steps: int, seed: int, interval: int = 500, source=scenario
) -> bytes:
    """The golden vector file for ``steps`` steps of ``source(config, steps, seed)`` (default
    ``scenario``) run by the Python model."""
    model = _PythonModel(config, weights)
    rec = record_struct(config.gauge_count)
    chk = checkpoint_struct(config.hidden_units)
    parts = [
        GOLDEN_HEADER.pack(
            GOLDEN_MAGIC, GOLDEN_VERSION, steps, config.gauge_count, config.hidden_units, interval, model.weight_crc32
        )
    ]
    for item in run_golden(model, config, steps, seed, interval, source):
        if isinstance(item, GoldenStep):
            parts.append(rec.pack(item.op, item.encoder_counts, item.setpoint_counts, item.tip_truth_counts,
                                  *item.strain_adc, item.torque_q15, item.state, item.weight_crc32))
        else:
            parts.append(chk.pack(*item))
    return b"".join(parts)


def write_golden(
    path: str | Path, config: ControllerConfig, weights: Weights | None, steps: int, seed: int, interval: int = 500,
    source=scenario,
) -> None:
    """Write ``golden_bytes`` to ``path``."""
    Path(path).write_bytes(golden_bytes(config, weights, steps, seed, interval, source))


def read_golden(data: bytes) -> tuple[tuple, list]:
    """``(header, items)`` of a golden file: items are ``GoldenStep`` and checkpoint tuples in order."""
    header = GOLDEN_HEADER.unpack_from(data, 0)
    magic, version, steps, gauges, hidden, interval, _ = header
    if magic != GOLDEN_MAGIC or version != GOLDEN_VERSION:
        raise ValueError(f"not a golden vector file (magic {magic!r}, version {version})")
    rec = record_struct(gauges)
    chk = checkpoint_struct(hidden)
    items: list = []
    off = GOLDEN_HEADER.size
    for k in range(steps):
        v = rec.unpack_from(data, off)
        off += rec.size
        items.append(GoldenStep(v[0], v[1], v[2], v[3], tuple(v[4 : 4 + gauges]), *v[4 + gauges :]))
        if (k + 1) % interval == 0 or k + 1 == steps:
            items.append(chk.unpack_from(data, off))
            off += chk.size
    if off != len(data):
        raise ValueError(f"golden file has {len(data) - off} trailing bytes")
    return header, items



# -- Cortex-M build report ------------------------------------------------------------------
CORE_OBJECTS = ("flexctl", "flexctl_crc", "fixed", "tables", "flexctl_tables")
FORBIDDEN_SYMBOLS = re.compile(r"^(__aeabi_[fd]\w*|malloc|free|calloc|realloc|__aeabi_[fd]2\w*)$")


class ArmReport(NamedTuple):
    """``make <cpu>`` in a bundle: sizes [bytes], worst stack depth of ``flexctl_step``, symbols."""

    cpu: str
    core_text: int        # controller objects (CORE_OBJECTS): code + const tables
    core_data: int
    core_bss: int
    all_text: int         # with the CAN code and example_main (the relocatable link)
    all_data: int
    all_bss: int
    step_stack_bytes: int # deepest call chain below flexctl_step (GCC -fcallgraph-info=su)
    stack_unknown: tuple[str, ...]  # callees without stack information (libgcc helpers)
    undefined: tuple[str, ...]
    forbidden: tuple[str, ...]      # undefined float / allocation symbols (must be empty)


def _stack_depth(ci_files: list[Path], root: str) -> tuple[int, tuple[str, ...]]:
    """Worst stack depth from ``root`` over the GCC call graphs (no recursion in the firmware)."""
    frame: dict[str, int] = {}
    edges: dict[str, set[str]] = {}
    for path in ci_files:
        text = path.read_text()
        for title, label in re.findall(r'node: \{ title: "([^"]+)" label: "([^"]+)"', text):
            m = re.search(r"\\n(\d+) bytes", label)
            if m:
                frame[title] = int(m.group(1))
        for src, dst in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
            edges.setdefault(src, set()).add(dst)
    unknown: set[str] = set()

    def depth(node: str, path: tuple[str, ...]) -> int:
        if node in path:
            raise ValueError(f"recursion through {node}")
        if node not in frame:
            unknown.add(node)
        return frame.get(node, 0) + max((depth(c, path + (node,)) for c in edges.get(node, ())), default=0)

    return depth(root, ()), tuple(sorted(unknown))


def arm_report(bundle: str | Path, cpu: str) -> ArmReport:
    """Run ``make <cpu>`` (cortex-m4 or cortex-m0plus) in ``bundle`` and summarise it."""
    bundle = Path(bundle)
    subprocess.run(["make", "-C", str(bundle), "-s", cpu], check=True, capture_output=True, text=True)
    build = bundle / "build" / cpu
    size = subprocess.run(
        ["arm-none-eabi-size", *(str(p) for p in sorted(build.glob("*.o")))], check=True, capture_output=True, text=True
    ).stdout
    rows = {Path(line.split()[5]).stem: tuple(int(v) for v in line.split()[:3]) for line in size.splitlines()[1:]}
    core = [rows[name] for name in CORE_OBJECTS]
    nm = subprocess.run(["arm-none-eabi-nm", "-u", str(build / "flexctl_all.o")], check=True, capture_output=True, text=True)
    undefined = tuple(line.split()[-1] for line in nm.stdout.splitlines() if line.strip())
    depth, unknown = _stack_depth(sorted(build.glob("*.ci")), "flexctl_step")
    return ArmReport(
        cpu,
        sum(r[0] for r in core),
        sum(r[1] for r in core),
        sum(r[2] for r in core),
        *rows["flexctl_all"],
        depth,
        unknown,
        undefined,
        tuple(s for s in undefined if FORBIDDEN_SYMBOLS.match(s)),
    )
