"""The friction feed-forward: float law against closed forms, fixed against float (LSB bound), C against fixed
(bit for bit, ctypes), off identical to the controller without it, learning blind to it, saturation after the sum."""

from __future__ import annotations

import dataclasses
import math
import random
from collections.abc import Iterator

import pytest

from firmware_model.c_controller import CController
from firmware_model.config import ENVELOPE_OFF, ControllerConfig, FrictionCompensation
from firmware_model.fixed import Q15_ONE, mul_gain
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.friction_comp import (
    STRIBECK_VALUES_Q15,
    FrictionParams,
    beam_stiffness_for,
    compensation_for,
    deflection_gain_for,
    feedforward_error_bound_lsb,
    feedforward_nm,
    feedforward_q15,
)
from firmware_model.interface import Command, Measurement

LIMIT_NM = 2.0
BENCH = FrictionCompensation(enabled=True, coulomb_nm=0.06, static_nm=0.078, stribeck_velocity_rad_s=0.05,
                             velocity_deadband_rad_s=0.02, error_deadband_rad=0.02)
"""flexsim.bench.realistic_bench() at a 2 N*m limit, with the default deadbands."""
BASE = ControllerConfig(tip_gain_rad_per_count=(-2e-5,), strain_offset_counts=(10,), torque_limit_nm=LIMIT_NM, **ENVELOPE_OFF)


def with_friction(fc: FrictionCompensation, config: ControllerConfig = BASE) -> ControllerConfig:
    return dataclasses.replace(config, friction_compensation=fc)


@pytest.mark.parametrize(("v", "e", "expected"), [
    (0.0, 0.0, 0.0),                      # standstill on the reference: nothing (no chatter)
    (0.02, 0.5, 0.06 + 0.018 * math.exp(-0.16)),  # velocity in its deadband: the reference's direction ...
    (0.0, 0.03, 0.5 * 0.078),             # ... ramping from de to 2 de
    (0.0, -0.05, -0.078),
    (0.03, 0.0, 0.5 * (0.06 + 0.018 * math.exp(-0.36))),   # half way up the velocity ramp
    (0.03, -1.0, 0.0),                    # ... the other half from the reference's (opposite) direction
    (-0.1, 1.0, -(0.06 + 0.018 * math.exp(-4.0))),         # moving: the velocity's sign, the Stribeck curve
    (5.0, -1.0, 0.06),                    # far above ws: Coulomb
])
def test_float_law_closed_form(v: float, e: float, expected: float) -> None:
    assert feedforward_nm(BENCH, v, e) == pytest.approx(expected, abs=1e-12)


BEAM = dataclasses.replace(BENCH, standstill_direction="beam", deflection_gain_nm_per_rad=0.5, torque_deadband_nm=0.0078)
"""BENCH with the standstill sign from the beam: deflection gain k 0.5 N*m/rad, dtau = 0.1 Ts."""


@pytest.mark.parametrize(("v", "e", "learned", "deflection", "expected"), [
    (0.0, 0.0, 0.0, 0.0, 0.0),                     # nothing pulls: nothing (no chatter)
    (0.0, 0.5, 0.0, 0.0, 0.0),                     # the reference far away no longer decides ...
    (0.0, 0.5, -0.02, 0.0, -0.078),                # ... the learned torque does (d = -0.02 beyond 2 dtau)
    (0.0, 0.5, 0.0117, 0.0, 0.5 * 0.078),          # d = 1.5 dtau: half way up the ramp
    (0.0, -0.5, 0.01, -0.06, -0.078),              # the beam's pull 0.5 * -0.06 = -0.03 outweighs the torque
    (0.0, -0.5, 0.01, -0.04, -(0.01 - 0.0078) / 0.0078 * 0.078),  # d = -0.01, on the ramp
    (0.0, 0.0, 0.02, -0.04, 0.0),                  # torque and pull cancel: the hub would not move
    (0.03, 1.0, -1.0, 0.0, 0.0),                   # half way up the velocity ramp, the other half from d < 0
    (-0.1, 1.0, 1.0, 1.0, -(0.06 + 0.018 * math.exp(-4.0))),  # moving: the velocity's sign, as "reference"
])
def test_float_beam_direction_closed_form(v: float, e: float, learned: float, deflection: float, expected: float) -> None:
    """ "beam": below dv the sign is ramp(learned + k * (tip - hub), dtau), whatever the reference says."""
    assert feedforward_nm(BEAM, v, e, learned, deflection) == pytest.approx(expected, abs=1e-12)


def test_beam_stiffness_is_the_cantilever_tip_load_stiffness() -> None:
    """3 EI / L: a tip force F bends the clamped-free beam by w = F L^3 / (3 EI), a tip angle w / L from the hub's
    line, while the hub feels F L: torque / angle = F L / (F L^2 / (3 EI)); the compensation_for default dtau."""
    ei, length = 0.117, 0.8
    force = 0.01
    deflection_rad = force * length**3 / (3 * ei) / length
    assert beam_stiffness_for(ei, length) == pytest.approx(force * length / deflection_rad, rel=1e-12)
    assert deflection_gain_for(ei, length) == pytest.approx(400 * 3 * ei / length)
    fc = compensation_for(0.06, 0.078, 0.05, 2**14, deflection_gain_for(ei, length))
    assert (fc.standstill_direction, fc.torque_deadband_nm) == ("beam", pytest.approx(0.0078))
    assert fc.deflection_gain_nm_per_rad == deflection_gain_for(ei, length)
    assert compensation_for(0.06, 0.078, 0.05, 2**14).standstill_direction == "reference"


COMPENSATIONS = [
    BENCH,
    FrictionCompensation(True, 0.3, 1.2, 0.5, 0.1, 0.001),
    FrictionCompensation(True, 0.05, 0.05, 0.001, 0.0001, 5.0),
    FrictionCompensation(True, 0.0, 2.0, 10.0, 3.0, 0.0001),
]
"""Compensations across the ranges: the bench's, static far above Coulomb, a tiny Stribeck velocity, no Coulomb."""


def test_stribeck_table_is_exp_minus_u_squared() -> None:
    assert len(STRIBECK_VALUES_Q15) == 257
    for i, value in enumerate(STRIBECK_VALUES_Q15):
        assert abs(value - math.exp(-((i / 64) ** 2)) * Q15_ONE) <= 0.5


@pytest.mark.parametrize("fc", COMPENSATIONS)
@pytest.mark.parametrize("signal_frac_bits", [16, 20, 24])
@pytest.mark.parametrize("gain", [0.7, 300.0])  # about the beam's pull 3 EI / L; deflection_gain_for's 400 x it
def test_fixed_within_the_stated_bound_of_float_beam_direction(fc: FrictionCompensation, signal_frac_bits: int,
                                                               gain: float) -> None:
    """ "beam": the float given the fixed model's learned torque and deflection; d's rounding within Ts / dtau LSB."""
    fc = dataclasses.replace(fc, standstill_direction="beam", deflection_gain_nm_per_rad=gain,
                             torque_deadband_nm=max(0.1 * fc.static_nm, 1e-4))
    config = dataclasses.replace(with_friction(fc), formats=dataclasses.replace(BASE.formats, signal_frac_bits=signal_frac_bits))
    p = FrictionParams.from_config(config)
    rng = random.Random(signal_frac_bits)
    scale = 2.0**signal_frac_bits
    dtau_q15 = fc.torque_deadband_nm / LIMIT_NM * Q15_ONE
    worst = 0.0
    for _ in range(4000):
        v_qs = round(rng.uniform(-4, 4) * rng.choice((fc.velocity_deadband_rad_s, fc.stribeck_velocity_rad_s)) * scale)
        learned_q15 = round(rng.uniform(-3, 3) * dtau_q15)
        deflection_qs = round(rng.uniform(-3, 3) * fc.torque_deadband_nm / gain * scale)
        got = feedforward_q15(p, v_qs, 0, learned_q15, deflection_qs)
        exact = feedforward_nm(fc, v_qs / scale, 0.0, learned_q15 / Q15_ONE * LIMIT_NM, deflection_qs / scale) / LIMIT_NM * Q15_ONE
        worst = max(worst, abs(got - exact))
    assert 0.0 < worst <= feedforward_error_bound_lsb(p)
    assert feedforward_q15(p, 0, 2**31 - 1, 0, 0) == 0  # the reference's direction is not used


@pytest.mark.parametrize("fc", COMPENSATIONS)
@pytest.mark.parametrize("signal_frac_bits", [16, 20, 24])
def test_fixed_within_the_stated_bound_of_float(fc: FrictionCompensation, signal_frac_bits: int) -> None:
    config = dataclasses.replace(with_friction(fc), formats=dataclasses.replace(BASE.formats, signal_frac_bits=signal_frac_bits))
    p = FrictionParams.from_config(config)
    rng = random.Random(signal_frac_bits)
    scale = 2.0**signal_frac_bits
    spans = (fc.velocity_deadband_rad_s, fc.stribeck_velocity_rad_s, 10.0)
    worst = 0.0
    for _ in range(4000):
        v_qs = round(rng.uniform(-4, 4) * rng.choice(spans) * scale)
        e_qs = round(rng.uniform(-3, 3) * fc.error_deadband_rad * scale)
        got = feedforward_q15(p, v_qs, e_qs)
        exact = feedforward_nm(fc, v_qs / scale, e_qs / scale) / LIMIT_NM * Q15_ONE
        worst = max(worst, abs(got - exact))
    assert worst <= feedforward_error_bound_lsb(p)
    assert feedforward_q15(p, 0, 0) == 0
    assert feedforward_q15(p, 2**31 - 1, -(2**31)) == round(fc.coulomb_nm / LIMIT_NM * Q15_ONE)


def drive(controllers, steps: int, seed: int, setpoint_span: int = 400) -> Iterator[list[Command]]:
    """The same random walk of measurements into every controller; yields their commands step by step."""
    rng = random.Random(seed)
    for c in controllers:
        c.enable()
    encoder = setpoint = 0
    for k in range(steps):
        encoder += rng.randint(-40, 40)
        if k % 300 == 0:
            setpoint = rng.randint(-setpoint_span, setpoint_span)
        m = Measurement(encoder, (rng.randint(-2000, 2000),), setpoint)
        yield [c.step(m) for c in controllers]


@pytest.mark.parametrize("kind", [FixedController, FloatController])
def test_off_is_the_controller_without_it(kind) -> None:
    """enabled = false with a model configured gives every command, weight and counter of the default config."""
    off = dataclasses.replace(BENCH, enabled=False)
    a, b = kind(BASE), kind(with_friction(off))
    for pair in drive([a, b], 3000, 1):
        assert pair[0] == pair[1]
    assert a.telemetry() == b.telemetry()


def test_learning_never_sees_the_feedforward() -> None:
    """Same measurements, compensation on and off: the same learning (weights, telemetry's learned torque), the
    commands differing by exactly the feed-forward (where the sum does not clip)."""
    off, on = FixedController(BASE), FixedController(with_friction(BENCH))
    p = FrictionParams.from_config(on.config)
    differ = 0
    for cmd_off, cmd_on in drive([off, on], 3000, 2):
        assert on.torque_prev_q15 == cmd_off.torque_q15
        differ += cmd_on.torque_q15 != cmd_off.torque_q15
    assert differ > 1000
    assert on.weights.hidden.tolist() == off.weights.hidden.tolist()
    assert on.telemetry() | {"torque_clamps": 0} == off.telemetry() | {"torque_clamps": 0}
    assert p.enabled == 1 and FrictionParams.from_config(off.config).enabled == 0


def test_command_is_learned_plus_feedforward_saturated_after_the_sum() -> None:
    c = FixedController(dataclasses.replace(with_friction(BENCH), learning_enabled=False))
    p = c.friction
    c.enable()
    rng = random.Random(3)
    encoder = 0
    for _ in range(500):
        encoder += rng.randint(-30, 30)
        setpoint = rng.randint(-200, 200)
        cmd = c.step(Measurement(encoder, (0,), setpoint))
        ff = feedforward_q15(p, c.v_hub_qs, mul_gain(setpoint - encoder, c.params.rad_per_count))
        assert cmd.torque_q15 == max(-32768, min(32767, c.torque_prev_q15 + ff))
    big = FixedController(dataclasses.replace(with_friction(FrictionCompensation(True, 1.0, 1.0, 0.05, 0.02, 0.02)),
                                              learning_enabled=False, init_weight_scale=4.0, weight_seed=4))
    big.enable()
    clipped = 0
    for k in range(200):
        cmd = big.step(Measurement(-k * 50, (0,), 4000))
        total = big.torque_prev_q15 + feedforward_q15(big.friction, big.v_hub_qs, mul_gain(4000 + k * 50, big.params.rad_per_count))
        assert cmd.torque_q15 == max(-32768, min(32767, total))
        clipped += total > 32767
    assert clipped > 0
    assert big.safety.torque_clamps >= clipped  # every clipped sum counted (and the network's own clamps)


def test_bad_values_name_the_field_and_range() -> None:
    with pytest.raises(ValueError, match=r"FrictionCompensation.static_nm = 0.01 is out of range; allowed 0.06 <= static_nm"):
        FrictionCompensation(True, 0.06, 0.01)
    with pytest.raises(ValueError, match=r"velocity_deadband_rad_s = 0.0 is out of range; allowed 0.0001"):
        FrictionCompensation(True, velocity_deadband_rad_s=0.0)
    with pytest.raises(ValueError, match=r"friction_compensation.static_nm = 3.0 is out of range; allowed 0.0 <= .* <= 2.0"):
        with_friction(FrictionCompensation(True, 1.0, 3.0))
    with pytest.raises(ValueError, match=r"^FrictionCompensation.standstill_direction = 'hub' is not allowed; choose one of reference, beam$"):
        FrictionCompensation(True, standstill_direction="hub")
    with pytest.raises(ValueError, match=r"^FrictionCompensation.deflection_gain_nm_per_rad = -1.0 is out of range; allowed 0.0 <= "):
        FrictionCompensation(True, deflection_gain_nm_per_rad=-1.0)
    with pytest.raises(ValueError, match=r"^FrictionCompensation.torque_deadband_nm = 0.0 is out of range; allowed 1e-06 <= "):
        FrictionCompensation(True, torque_deadband_nm=0.0)
    # a wrong-signed compensation (pushing with the motion's friction reversed) cannot be configured
    with pytest.raises(ValueError, match=r"^FrictionCompensation.coulomb_nm = -0.06 is out of range; allowed 0.0 <= coulomb_nm"):
        FrictionCompensation(True, -0.06, 0.078)
    with pytest.raises(ValueError, match=r"^FrictionCompensation.static_nm = -0.078 is out of range; allowed 0.0 <= static_nm"):
        FrictionCompensation(True, 0.0, -0.078)


@pytest.fixture(scope="module")
def c_pair():
    config = with_friction(FrictionCompensation(True, 0.05, 0.08, 0.5, 0.1, 0.01), dataclasses.replace(BASE, torque_limit_nm=0.5))
    return CController(config), FixedController(config)


def test_c_is_bit_exact_with_the_fixed_model(c_pair) -> None:
    c, f = c_pair
    with_ff = 0
    for cmd_c, cmd_f in drive([c, f], 20000, 4, setpoint_span=3000):
        assert cmd_c == cmd_f
        with_ff += cmd_f.torque_q15 != f.torque_prev_q15
    assert with_ff > 10000
    assert c.telemetry() == f.telemetry()


def test_c_is_bit_exact_with_the_fixed_model_beam_direction() -> None:
    """ "beam" through ctypes: the same commands, the standstill sign taken from learned torque + beam pull."""
    fc = FrictionCompensation(True, 0.05, 0.08, 0.5, 0.1, 0.01, "beam", 0.4, 0.008)
    config = with_friction(fc, dataclasses.replace(BASE, torque_limit_nm=0.5))
    c, f = CController(config), FixedController(config)
    reference = FixedController(with_friction(dataclasses.replace(fc, standstill_direction="reference"), config))
    differs = 0
    for cmd_c, cmd_f, cmd_r in drive([c, f, reference], 20000, 8, setpoint_span=3000):
        assert cmd_c == cmd_f
        differs += cmd_f != cmd_r
    assert differs > 100  # the mode changed the commands (247 steps: the walk is mostly above dv)
    assert c.telemetry() == f.telemetry()


@pytest.mark.parametrize("kind", [FixedController, FloatController])
def test_switched_at_run_time_outside_run_only(kind) -> None:
    """``set_friction_compensation``: refused in RUN; switched off in READY the commands are the config-off ones."""
    on, off = kind(with_friction(BENCH)), kind(with_friction(dataclasses.replace(BENCH, enabled=False)))
    on.enable()
    assert on.set_friction_compensation(False) is False
    on.disable()
    assert on.set_friction_compensation(False) is True
    for pair in drive([on, off], 1000, 5):
        assert pair[0] == pair[1]


def test_c_switch_matches_the_model(c_pair) -> None:
    c, f = c_pair
    for model in (c, f):
        model.disable()
        assert model.set_friction_compensation(False) is True
        model.enable()
        assert model.set_friction_compensation(True) is False
    for cmd_c, cmd_f in drive([c, f], 2000, 6, setpoint_span=3000):
        assert cmd_c == cmd_f and cmd_f.torque_q15 == f.torque_prev_q15  # off: the learned torque
    for model in (c, f):
        model.disable()
        assert model.set_friction_compensation(True) is True
    differ = 0
    for cmd_c, cmd_f in drive([c, f], 2000, 7, setpoint_span=3000):
        assert cmd_c == cmd_f
        differ += cmd_f.torque_q15 != f.torque_prev_q15
    assert differ > 1000
