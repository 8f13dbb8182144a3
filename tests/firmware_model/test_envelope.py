"""Motion envelope (issue 10 item 7): a run that leaves it stops itself, in float, fixed and C.

Each diverging sequence is fed to the three controllers; the step it trips at is computed here
independently from the sequence (angle, strain) or from the float observer twin (velocity).
From that step on the state is FAULT(ENVELOPE) with zero torque, latched while the measurement
returns inside, until ``reset``; fixed and C agree on every command and telemetry value.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from firmware_model.c_controller import CController
from firmware_model.c_bundle import build_host
from firmware_model.config import ENVELOPE_OFF, ControllerConfig
from firmware_model.estimators import TrackingObserver
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import ControllerState, FaultCode, Measurement

CONFIG = ControllerConfig(
    tip_gain_rad_per_count=(-2e-5, 1e-5), strain_offset_counts=(50, -20), learning_rate=0.02, init_weight_scale=0.3,
    envelope_hub_angle_rad=2.0, envelope_hub_velocity_rad_s=30.0, envelope_strain_counts=20000,
)


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    return build_host(CONFIG, tmp_path_factory.mktemp("c-envelope")) / "build" / "libflexctl.so"


def _controllers(library):
    return {"float": FloatController(CONFIG), "fixed": FixedController(CONFIG), "c": CController(CONFIG, library_path=library)}


def _angle_runaway() -> list[Measurement]:
    """Hub angle growing by 3 % per step from 200 counts (a diverging loop), strain quiet."""
    return [Measurement(round(200 * 1.03**k), (50, -20), 0) for k in range(250)]


def _velocity_runaway() -> list[Measurement]:
    """Constant acceleration 400 rad/s^2 from rest; angle check left wide (it would trip later)."""
    rpc = CONFIG.rad_per_count
    return [Measurement(round(0.5 * 400 * (k * CONFIG.period_s) ** 2 / rpc), (50, -20), 0) for k in range(100)]


def _strain_runaway() -> list[Measurement]:
    """Gauge 1 oscillating with a growing amplitude (gauge 0 quiet): any gauge trips."""
    return [Measurement(0, (50, int(max(-32768, min(32767, -20 + 300 * 1.05**k * math.sin(0.7 * k))))), 0) for k in range(120)]


def _first_trip(sequence: list[Measurement], kind: str) -> int:
    """The step the envelope trips at, computed from the sequence (not by a controller)."""
    obs = TrackingObserver(CONFIG.period_s, CONFIG.velocity_observer_hz)
    for k, m in enumerate(sequence):
        v = obs.update(m.encoder_counts * CONFIG.rad_per_count)
        if kind == "angle" and abs(m.encoder_counts) * CONFIG.rad_per_count > CONFIG.envelope_hub_angle_rad:
            return k
        if kind == "velocity" and abs(v) > CONFIG.envelope_hub_velocity_rad_s:
            return k
        offsets = CONFIG.strain_offset_counts
        if kind == "strain" and any(abs(a - o) > CONFIG.envelope_strain_counts for a, o in zip(m.strain_adc, offsets)):
            return k
    raise AssertionError("the sequence never leaves the envelope")


@pytest.mark.parametrize("kind, sequence", [("angle", _angle_runaway()), ("velocity", _velocity_runaway()),
                                            ("strain", _strain_runaway())])
def test_a_diverging_run_stops_itself(library, kind: str, sequence: list[Measurement]) -> None:
    trip = _first_trip(sequence, kind)
    assert trip > 5
    if kind == "velocity":  # the velocity bound is what stops it, well before the angle bound would
        assert trip < _first_trip(sequence, "angle")
    for name, ctl in _controllers(library).items():
        ctl.enable()
        commands = [ctl.step(m) for m in sequence]
        states = [c.state for c in commands]
        assert states[:trip] == [ControllerState.RUN] * trip, name
        assert states[trip:] == [ControllerState.FAULT] * (len(sequence) - trip), name
        assert all(c.torque_q15 == 0 for c in commands[trip:]), name
        assert any(c.torque_q15 != 0 for c in commands[:trip]), name
        t = ctl.telemetry()
        assert (t["fault_code"], t["faults"]) == (FaultCode.ENVELOPE, 1), name
        # latched: back inside the envelope, still FAULT and no torque until reset
        inside = Measurement(0, (50, -20), 0)
        assert ctl.step(inside).state == ControllerState.FAULT
        ctl.reset()
        ctl.enable()
        assert ctl.step(inside).state == ControllerState.RUN, name


def test_reset_outside_the_envelope_faults_again_on_the_next_step(library) -> None:
    outside = Measurement(round(2.5 / CONFIG.rad_per_count), (50, -20), 0)
    for name, ctl in _controllers(library).items():
        ctl.enable()
        assert ctl.step(outside).state == ControllerState.FAULT, name
        ctl.reset()
        ctl.enable()
        cmd = ctl.step(outside)
        assert (cmd.state, cmd.torque_q15, ctl.telemetry()["faults"]) == (ControllerState.FAULT, 0, 2), name


def test_fixed_and_c_identical_through_envelope_trips(library) -> None:
    fixed, c = FixedController(CONFIG), CController(CONFIG, library_path=library)
    for ctl in (fixed, c):
        ctl.enable()
    for sequence in (_angle_runaway(), _velocity_runaway(), _strain_runaway()):
        for m in sequence:
            assert fixed.step(m) == c.step(m)
            assert fixed.telemetry() == c.telemetry()
        for ctl in (fixed, c):
            ctl.reset()
            ctl.enable()


def test_envelope_off_lets_the_same_runaway_run() -> None:
    ctl = FixedController(dataclasses.replace(CONFIG, **ENVELOPE_OFF))
    ctl.enable()
    assert all(ctl.step(m).state == ControllerState.RUN for m in _angle_runaway())


@pytest.mark.parametrize("kwargs, message", [
    (dict(envelope_hub_angle_rad=0.0), r"envelope_hub_angle_rad = 0\.0 is out of range; allowed 0\.001 <= envelope_hub_angle_rad"),
    (dict(envelope_hub_velocity_rad_s=-1.0), r"envelope_hub_velocity_rad_s = -1\.0 is out of range"),
    (dict(envelope_strain_counts=0), r"envelope_strain_counts = 0 is out of range; allowed 1 <= envelope_strain_counts <= 65536"),
    (dict(envelope_strain_counts=100.5), r"envelope_strain_counts = 100\.5 must be an int"),
])
def test_envelope_fields_are_validated(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        ControllerConfig(**kwargs)
