"""Golden vectors of the C port: seeded test drives run by the Python model, written and read back.

The fixed-point model (``FixedController``) drives a ``scenario``-like source (closed loop on a
toy plant, random and extreme integers, mode commands; ``excursion_scenario`` adds diverging
runs that trip the motion envelope, ``nyquist_scenario`` the worst input for the Tustin state)
and records every output; ``golden_runner.c`` and ``tests/test_c_port.py`` replay the files
through the C.

File layout (``*.golden``, little-endian):
  header   ``GOLDEN_HEADER``: magic ``FLXG``, version, steps, gauges, hidden units,
           checkpoint interval, CRC-32 of the initial weights.
  record   per step: op (``GoldenOp``, applied before the step), encoder, setpoint, tip
           truth (int32), strain ADC (int16 x gauges); expected torque_q15 (int16), state
           (uint8), weight CRC-32 (uint32).
  checkpoint after every ``interval``-th step and after the last: fault code, learning
           flag, the five counters, the six Q.S telemetry integers (uint32/int32), the
           supervisor's filtered cost (int32 Q.S), its three counters (uint32) and its
           fixed-gain flag (uint8), and
           every master weight (int64). (Version 1 had no supervisor fields.)
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from enum import IntEnum
from pathlib import Path
from typing import NamedTuple

import numpy as np

from firmware_model.config import ControllerConfig
from firmware_model.fixed_controller import COLUMNS, FixedController
from firmware_model.interface import Measurement
from firmware_model.weights import Weights

GOLDEN_MAGIC = b"FLXG"
GOLDEN_VERSION = 2
GOLDEN_HEADER = struct.Struct("<4sIIIIII")
GOLDEN_CHECKPOINT_WORDS = "<BBIIIIIiiiiiiiIIIB"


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
    CORRUPT_SNAPSHOT = 10  # flip bit 0 of the supervisor's snapshot of master hidden weight 0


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
        t["cost_filtered_qs"],
        t["supervisor_freezes"],
        t["supervisor_fallbacks"],
        t["supervisor_crc_mismatches"],
        t["supervisor_law_active"],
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
    elif op == GoldenOp.CORRUPT_SNAPSHOT:
        model.corrupt_snapshot()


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

    def corrupt_snapshot(self) -> None:
        self.model.supervisor.snapshot_hidden_qm[0] ^= 1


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


def supervisor_scenario(config: ControllerConfig, steps: int, seed: int) -> Iterator[tuple[int, Measurement]]:
    """``scenario`` with the learning supervisor exercised: learning switched on again every 100..400
    steps (a trip freezes it) and the supervisor's snapshot corrupted every 800..2000 steps (the next
    trip falls back to the initial weights and counts a CRC mismatch). The extra ops replace NONE ops
    of the inner scenario, so none of its own is lost."""
    inner = scenario(config, steps, seed)
    rng = np.random.default_rng(seed + 2_000_003)
    next_on, next_corrupt = int(rng.integers(100, 400)), int(rng.integers(800, 2000))
    item = next(inner)
    for k in range(steps):
        op, m = item
        if op == GoldenOp.NONE and k >= next_corrupt:
            op, next_corrupt = int(GoldenOp.CORRUPT_SNAPSHOT), k + int(rng.integers(800, 2000))
        elif op == GoldenOp.NONE and k >= next_on:
            op, next_on = int(GoldenOp.LEARNING_ON), k + int(rng.integers(100, 400))
        torque = yield op, m
        if k + 1 < steps:
            item = inner.send(torque)


def steady_scenario(learning: bool):
    """A ``scenario``-like source for cost measurements: armed and enabled (ops ARM, ENABLE, then
    learning on or off), small random sensor values (the hub within +-40 counts, so the motion
    envelope never trips and every step runs the full path: with ``learning`` every step after
    the first learns). Used by ``benchmarks/bench_c_step.py`` and the emulator tests."""

    def source(config: ControllerConfig, steps: int, seed: int) -> Iterator[tuple[int, Measurement]]:
        rng = np.random.default_rng(seed)
        ops = [GoldenOp.ARM, GoldenOp.ENABLE, GoldenOp.LEARNING_ON if learning else GoldenOp.LEARNING_OFF]
        for _ in range(steps):
            m = Measurement(int(rng.integers(-40, 40)), (int(rng.integers(-500, 500)),), int(rng.integers(-500, 500)))
            yield (int(ops.pop(0)) if ops else GoldenOp.NONE), m

    return source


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
