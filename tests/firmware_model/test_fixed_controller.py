"""FixedController: agreement with FloatController, learning without stall, safety, no allocation, ints only."""

from __future__ import annotations

import dataclasses
import gc
import math
import random
import struct
import tracemalloc
import zlib

import numpy as np
import pytest

from firmware_model.config import ENVELOPE_OFF, ControllerConfig, FixedFormats
from firmware_model.fixed import rshift_round
from firmware_model.estimators import TrackingObserver
from firmware_model.fixed_controller import FixedController, FixedParams
from firmware_model.float_controller import FloatController
from firmware_model.interface import ControllerState, FaultCode, Measurement
from firmware_model.tables import CRC32_INIT, Crc32
from firmware_model.weights import Weights, initial_weights

CONFIG = ControllerConfig(
    tip_gain_rad_per_count=(1e-4,), strain_offset_counts=(10,), init_weight_scale=0.5, learning_rate=0.05, torque_limit_nm=0.5
)


def random_measurements(n: int, seed: int) -> list[Measurement]:
    """A random walk of the hub, random strain and a setpoint that steps around."""
    rng = random.Random(seed)
    enc, out = 0, []
    for _ in range(n):
        enc += rng.randint(-30, 30)
        out.append(Measurement(enc, (rng.randint(-2000, 2000),), rng.choice([0, 2000, -1500])))
    return out


@pytest.mark.parametrize(("learning", "max_lsb", "rms_lsb"), [(False, 2, 0.7), (True, 4, 0.8)])
def test_agrees_with_float_controller(learning: bool, max_lsb: int, rms_lsb: float) -> None:
    """Same weights, same inputs, 300 steps in RUN: torque within a few Q15 LSB (tanh table <= 1 LSB,
    Q15 inputs +-0.5 LSB each, one extra rounding of the Q15 torque)."""
    config = ControllerConfig(**{**CONFIG.__dict__, "learning_enabled": learning})
    w = initial_weights(config)
    fixed, ref = FixedController(config, w.copy()), FloatController(config, w.copy())
    fixed.enable()
    ref.enable()
    diffs = []
    for m in random_measurements(300, seed=11):
        diffs.append(fixed.step(m).torque_q15 - ref.step(m).torque_q15)
    d = np.array(diffs)
    assert np.max(np.abs(d)) <= max_lsb
    assert np.sqrt(np.mean(d**2.0)) <= rms_lsb
    assert np.max(np.abs(fixed.weights.hidden - ref.weights.hidden)) <= 2e-4
    assert np.max(np.abs(fixed.weights.output - ref.weights.output)) <= 2e-4
    if learning:  # the weights really moved, so the comparison above means something
        assert np.max(np.abs(ref.weights.hidden - w.hidden)) > 0.05
    t_fixed, t_ref = fixed.telemetry(), ref.telemetry()
    assert set(t_ref) <= set(t_fixed)
    for key, tol in (("e_tip_rad", 2e-6), ("v_hub_rad_s", 2e-6), ("cost_tip", 1e-5), ("cost_velocity", 1e-3)):
        assert abs(t_fixed[key] - t_ref[key]) <= tol, key
    assert t_fixed["saturations"] == t_ref["saturations"]


def exact_bias_config(formats: FixedFormats) -> ControllerConfig:
    # e = 2**-16 rad (one strain count through a 2**-16 rad/count gauge), Q = 1/16:
    # dJ/dtau = -2**-20 (1 LSB of Q20), limit 1 N*m, lr 2**-10 -> bias step 2**-30 per sample
    # = 2**-6 LSB of the Q24 forward weight, 2**10 LSB of the Q40 master.
    return ControllerConfig(
        tip_gain_rad_per_count=(2.0**-16,), strain_offset_counts=(0,), q=1.0 / 16, r=0.0, s=0.0,
        torque_limit_nm=1.0, learning_rate=2.0**-10, formats=formats,
    )


def zero_weights(h: int) -> Weights:
    return Weights(np.zeros((h, 10)), np.zeros(h + 1))


def test_tiny_constant_gradient_moves_weight_by_expected_amount() -> None:
    config = exact_bias_config(FixedFormats())
    c = FixedController(config, zero_weights(config.hidden_units))
    c.enable()
    m = Measurement(0, (-1,), 0)
    steps = 6400
    for _ in range(steps + 1):  # the first RUN step only stores, it has no previous RUN step to learn from
        c.step(m)
    assert c.learn_steps == steps
    assert c.dj_dtau_qs == -1
    assert c.m_output_qm[-1] == steps * 2**10            # 6400 * 2**-30 exactly, in Q40
    assert c.w_output_qw[-1] == 100                       # round(6400 / 64) LSB of Q24
    assert all(v == 0 for v in c.w_output_qw[:-1]) and all(v == 0 for v in c.w_hidden_qw)


def test_without_wide_master_the_same_gradient_stalls() -> None:
    config = exact_bias_config(FixedFormats(master_frac_bits=24))
    c = FixedController(config, zero_weights(config.hidden_units))
    c.enable()
    for _ in range(500):
        c.step(Measurement(0, (-1,), 0))
    assert c.learn_steps == 499 and c.w_output_qw[-1] == 0  # 2**-6 LSB rounds to 0 every time


def test_params_are_integers_and_tustin_exact_at_8ms() -> None:
    p = FixedParams.from_config(CONFIG)
    assert p.inv_period_qv == 125 * 256
    for name, value in p.__dict__.items():
        flat = value if isinstance(value, tuple) else (value,)
        for v in flat:
            assert all(type(x) is int for x in (v if isinstance(v, tuple) else (v,))), name


def test_params_reject_constant_that_does_not_fit() -> None:
    with pytest.raises(ValueError, match="q . c2b"):
        FixedParams.from_config(ControllerConfig(q=1e6, c2b=1e6))


def test_tustin_constant_angle_zero_and_ramp_alternates_exactly() -> None:
    c = FixedController(dataclasses.replace(CONFIG, velocity_estimator="tustin"))
    for _ in range(20):
        c.step(Measurement(12345, (10,), 0))
        assert c.v_hub_qs == 0
    c.reset()
    u = 7  # counts per step: Tustin from rest gives 2u/T, 0, 2u/T, 0, ... (pole at z = -1)
    for k in range(12):
        c.step(Measurement(1000 + u * k, (10,), 0))
        expected_rad_s = (2 * u / 0.008 if k % 2 else 0.0) * 2 * np.pi / 16384
        assert abs(c.v_hub_qs / 2**20 - expected_rad_s) <= 2**-20


def test_filtered_velocity_tracks_float_recurrence() -> None:
    config = ControllerConfig(velocity_estimator="filtered", velocity_filter_hz=5.0)
    c = FixedController(config)
    a = 1 - np.exp(-2 * np.pi * 5.0 * 0.008)
    v, prev = 0.0, None
    rng = random.Random(2)
    enc = 0
    for _ in range(200):
        enc += rng.randint(-20, 40)
        raw = 0.0 if prev is None else (enc - prev) * 2 * np.pi / 16384 / 0.008
        v += a * (raw - v)
        prev = enc
        c.step(Measurement(enc, (0,), 0))
        assert abs(c.v_hub_qs / 2**20 - v) <= 4 * 2**-20 / a  # rounding of ~2 LSB per step, decaying with 1 - a


def test_zero_torque_outside_run_and_safety_transitions() -> None:
    c = FixedController(CONFIG)
    m = Measurement(100, (500,), 3000)
    assert c.step(m).torque_q15 == 0 and c.safety.state == ControllerState.INIT
    c.enable()
    cmd = c.step(m)
    assert cmd.state == ControllerState.RUN and cmd.torque_q15 == c.o_q15
    c.on_sensor_timeout()
    cmd = c.step(m)
    assert (cmd.state, cmd.torque_q15, c.safety.fault_code) == (ControllerState.FAULT, 0, FaultCode.SENSOR_TIMEOUT)
    c.enable()
    assert c.step(m).state == ControllerState.FAULT  # latched
    c.reset()
    assert c.step(m).state == ControllerState.READY and c.first_sample == 0
    c.enable()
    c.disable()
    assert c.step(m).torque_q15 == 0


def test_weight_corruption_latches_checksum_fault() -> None:
    c = FixedController(CONFIG)
    c.enable()
    m = Measurement(0, (0,), 1000)
    c.step(m)
    c.m_hidden_qm[7] ^= 1 << 3  # one flipped bit in a master weight
    cmd = c.step(m)
    assert (cmd.state, cmd.torque_q15, c.safety.fault_code) == (ControllerState.FAULT, 0, FaultCode.WEIGHT_CHECKSUM)


def test_checksum_is_crc32_of_little_endian_weights() -> None:
    c = FixedController(CONFIG)
    c.enable()
    for m in random_measurements(30, seed=1):
        c.step(m)
    blob = struct.pack(
        f"<{len(c.w_hidden_qw) + len(c.w_output_qw)}i{len(c.m_hidden_qm) + len(c.m_output_qm)}q",
        *c.w_hidden_qw, *c.w_output_qw, *c.m_hidden_qm, *c.m_output_qm,
    )
    table = c.crc  # the table-driven CRC-32 the C port runs
    reference = table.update_words64(table.update_words32(CRC32_INIT, c.w_hidden_qw + c.w_output_qw),
                                     c.m_hidden_qm + c.m_output_qm) ^ CRC32_INIT
    assert c.weight_crc32 == reference == zlib.crc32(blob) == c.telemetry()["weight_crc32"]
    d = c.params.master_shift
    assert all(w == rshift_round(mm, d) for w, mm in zip(c.w_hidden_qw + c.w_output_qw, c.m_hidden_qm + c.m_output_qm))


def test_table_crc32_equals_zlib_on_extreme_and_random_words() -> None:
    """``Crc32`` (the C's table algorithm) and ``zlib.crc32`` (``step()``'s) agree on the weight layout."""
    rng = random.Random(4)
    words32 = [-(2**31), 2**31 - 1, -1, 0, 1] + [rng.randint(-(2**31), 2**31 - 1) for _ in range(100)]
    words64 = [-(2**63), 2**63 - 1, -1, 0, 1] + [rng.randint(-(2**63), 2**63 - 1) for _ in range(100)]
    table = Crc32()
    crc = table.update_words64(table.update_words32(CRC32_INIT, words32), words64) ^ CRC32_INIT
    assert crc == zlib.crc32(struct.pack(f"<{len(words32)}i{len(words64)}q", *words32, *words64))


def test_learning_freeze_keeps_weights() -> None:
    c = FixedController(CONFIG)
    c.enable()
    c.set_learning(False)
    before = list(c.m_hidden_qm) + list(c.m_output_qm)
    for m in random_measurements(50, seed=3):
        c.step(m)
    assert list(c.m_hidden_qm) + list(c.m_output_qm) == before and c.learn_steps == 0
    c.set_learning(True)
    for m in random_measurements(5, seed=3):
        c.step(m)
    assert list(c.m_hidden_qm) + list(c.m_output_qm) != before


def test_set_weights_round_trip_and_range_check() -> None:
    w = initial_weights(CONFIG)
    c = FixedController(CONFIG, w)
    assert np.max(np.abs(c.weights.hidden - w.hidden)) <= 2.0**-41
    big = w.copy()
    big.hidden[2, 3] = 200.0  # forward weights are Q7.24: |w| < 128
    with pytest.raises(ValueError, match=r"Weights.hidden\[2,3\]"):
        FixedController(CONFIG, big)


def test_bad_measurement_raises_naming_field() -> None:
    c = FixedController(CONFIG)
    with pytest.raises(ValueError, match="strain_adc"):
        c.step(Measurement(0, (0, 0), 0))
    with pytest.raises(ValueError, match="encoder_counts"):
        c.step(Measurement(2**31, (0,), 0))
    with pytest.raises(ValueError, match=r"strain_adc\[i\]"):
        c.step(Measurement(0, (40000,), 0))


def state_values(c: FixedController) -> list[object]:
    """Every value of the controller's mutable state (lists flattened)."""
    skip = {"config", "params", "friction", "tanh", "trig", "crc", "_crc_layout", "_crc_bytes", "safety", "sat", "clamp",
            "supervisor", "observer"}
    values: list[object] = []
    if c.observer is not None:  # the full-state cost's observer: its integer state
        values += [*c.observer.z_qs, c.observer.desired_prev_counts, c.observer.first]
    supervisor = {k: v for k, v in vars(c.supervisor).items() if k not in ("params", "crc")}
    for name, value in [*vars(c).items(), *supervisor.items()]:
        if name in skip:
            continue
        if name == "initial_masters":
            value = [*value[0], *value[1]]
        values.extend(value if isinstance(value, list) else [value])
    values += [c.sat.count, c.clamp.count, *c.safety.counters().values()]
    return values


def test_no_float_reaches_integer_state() -> None:
    c = FixedController(ControllerConfig(velocity_estimator="filtered", tip_gain_rad_per_count=(1e-4, -2e-5), strain_offset_counts=(3, -4)))
    c.enable()
    rng = random.Random(9)
    for k in range(2000):
        c.step(Measurement(k * 3 + rng.randint(-5, 5), (rng.randint(-900, 900), rng.randint(-900, 900)), 2000))
    values = state_values(c)
    assert len(values) > 2 * 89  # forward and master weights at least
    bad = [v for v in values if type(v) is not int]
    assert not bad


def test_step_is_allocation_free() -> None:
    """No net growth over 10,000 steps under tracemalloc after a 200-step warm-up (traced from
    before the warm-up, so freed warm-up objects count), and no new numpy memory. The slack is
    for int objects whose digit count changes (a weight crossing 2**30 grows by 4 bytes; about
    200 int slots) and for the returned Command kept alive by the caller's last reference. The warm-up
    is longer than the supervisor's snapshot interval (250 learning steps): from the first snapshot on,
    it holds its own copy of the master ints (one more bounded set, taken before ``before``)."""
    c = FixedController(CONFIG)
    c.enable()
    ms = random_measurements(1000, seed=5)
    tracemalloc.start()
    try:
        for m in ms[:300]:
            c.step(m)
        gc.collect()
        before = tracemalloc.take_snapshot()
        for k in range(10_000):
            c.step(ms[k % 1000])
        gc.collect()
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    growth = sum(s.size_diff for s in after.compare_to(before, "filename"))
    assert growth <= 2048
    numpy_domain = tracemalloc.DomainFilter(True, np.lib.tracemalloc_domain)
    assert len(after.filter_traces([numpy_domain]).traces) <= len(before.filter_traces([numpy_domain]).traces)


def test_deterministic_bit_for_bit() -> None:
    a, b = FixedController(CONFIG), FixedController(CONFIG)
    a.enable()
    b.enable()
    ms = random_measurements(100, seed=8)
    assert [a.step(m).torque_q15 for m in ms] == [b.step(m).torque_q15 for m in ms]
    assert a.m_hidden_qm == b.m_hidden_qm and a.weight_crc32 == b.weight_crc32


# -- tracking observer and the Tustin state saturation -------------------------------------------
def test_observer_fixed_tracks_its_float_twin() -> None:
    """Same encoder sequence (a chirp through a 14-bit encoder, |v| up to ~7 rad/s): v differs by less
    than 5e-5 rad/s (50 LSB of Q20; the gains are quantised to 2**-23 relative)."""
    config = dataclasses.replace(CONFIG, velocity_estimator="observer", velocity_observer_hz=20.0)
    fixed = FixedController(config)
    twin = TrackingObserver(config.period_s, config.velocity_observer_hz)
    worst = 0.0
    for k in range(3000):
        t = k * config.period_s
        counts = round(3000 * math.sin(2 * math.pi * (0.2 + 0.5 * t) * t))
        fixed.step(Measurement(counts, (10,), 0))
        worst = max(worst, abs(fixed.v_hub_qs / 2**20 - twin.update(counts * config.rad_per_count)))
    assert worst < 5e-5


def test_observer_follows_the_encoder_across_the_int32_wrap() -> None:
    """An int32 counter running over INT32_MAX wraps to INT32_MIN; the observer error is taken
    modulo 2**32 counts, so the velocity stays at the true 100 counts per period."""
    fixed = FixedController(dataclasses.replace(CONFIG, velocity_estimator="observer", **ENVELOPE_OFF))
    u = 100
    start = 2**31 - 1 - 300 * u
    expected = u / 0.008 * 2 * math.pi / 16384
    for k in range(600):
        counts = (start + u * k + 2**31) % 2**32 - 2**31
        fixed.step(Measurement(counts, (10,), counts))  # setpoint = hub: no error to saturate
        if k > 250:
            assert abs(fixed.v_hub_qs / 2**20 - expected) < 1e-4, k
    assert fixed.safety.saturations == 0


def test_tustin_state_saturates_on_an_encoder_alternating_between_the_extremes() -> None:
    """Issue 11: before, x grew by 2**47 per sample without bound (C: signed overflow after ~33,555
    samples). Now it stops at +-2**60 (counted), so -2x + 2k y and every other state fit int64."""
    fixed = FixedController(dataclasses.replace(CONFIG, velocity_estimator="tustin", **ENVELOPE_OFF))
    fixed.enable()
    seen = set()
    for k in range(20_000):
        hi = k % 2 == 0
        fixed.step(Measurement(2**31 - 1 if hi else -(2**31), (32767 if hi else -32768,), 0))
        seen.add(abs(fixed.tustin_x_qv))
        assert abs(fixed.tustin_x_qv) <= 2**60
    assert 2**60 in seen
    assert fixed.safety.saturations > 10_000
    assert fixed.safety.state == ControllerState.RUN
