"""Run-time parameter writes and the weight reset: float, fixed, baseline and the C port."""

from __future__ import annotations

import dataclasses
import random

import pytest

from firmware_model.baseline import BaselineController, BaselineGains
from firmware_model.c_contract import RUNTIME_GAINS
from firmware_model.c_controller import CController
from firmware_model.config import ENVELOPE_OFF, RUNTIME_PARAMETERS, ControllerConfig
from firmware_model.fixed_controller import FixedController, FixedParams
from firmware_model.float_controller import FloatController
from firmware_model.interface import ControllerState, FaultCode, Measurement
from firmware_model.weights import Weights, initial_weights

CONFIG = ControllerConfig(tip_gain_rad_per_count=(2e-4,), tip_blend=0.8, strain_rate_weight=0.3, **ENVELOPE_OFF,
                          supervisor_enabled=False)
# tip != hub: tip_blend matters; W > 0: c3b matters; envelope and supervisor off: random drives
CHANGES = {"q": 2.5, "r": 0.25, "s": 0.6, "learning_rate": 0.4, "c1b": -0.5, "c2b": 1.5,
           "tip_blend": 0.4, "strain_rate_weight": 1.5, "c3b": -0.7}


def _drive(seed: int, steps: int) -> list[Measurement]:
    rng = random.Random(seed)
    return [Measurement(rng.randint(-3000, 3000), (rng.randint(-600, 600),), rng.randint(-3000, 3000))
            for _ in range(steps)]


def _torques(controller, measurements: list[Measurement]) -> list[int]:
    return [controller.step(m).torque_q15 for m in measurements]


def test_runtime_gains_are_exactly_the_constants_the_parameters_change():
    base = FixedParams.from_config(CONFIG)
    changed: set[str] = set()
    for name, value in CHANGES.items():
        new = FixedParams.from_config(dataclasses.replace(CONFIG, **{name: value}))
        changed |= {f.name for f in dataclasses.fields(base) if getattr(base, f.name) != getattr(new, f.name)}
    assert changed == set(RUNTIME_GAINS)
    assert set(CHANGES) == set(RUNTIME_PARAMETERS)


@pytest.mark.parametrize("kind", [FixedController, FloatController])
@pytest.mark.parametrize("name", sorted(CHANGES))
def test_write_in_ready_equals_a_controller_built_with_that_value(kind, name):
    drive = _drive(1, 400)
    changed = kind(CONFIG)
    changed.arm()
    assert changed.set_parameter(name, CHANGES[name]) is True
    changed.enable()
    expected = kind(dataclasses.replace(CONFIG, **{name: CHANGES[name]}))
    expected.enable()
    untouched = kind(CONFIG)
    untouched.enable()
    torques = _torques(changed, drive)
    assert torques == _torques(expected, drive)
    assert changed.telemetry() == expected.telemetry()
    assert torques != _torques(untouched, drive)  # the change matters


@pytest.mark.parametrize("kind", [FixedController, FloatController])
def test_writes_refused_in_run_and_fault_and_bad_values_raise(kind):
    c = kind(CONFIG)
    c.enable()
    c.step(Measurement(0, (0,), 0))
    assert c.set_parameter("learning_rate", 0.5) is False
    c.on_sensor_timeout()
    assert c.set_parameter("learning_rate", 0.5) is False
    assert c.config.learning_rate == CONFIG.learning_rate
    c.reset()
    with pytest.raises(ValueError, match=r"learning_rate = 500.0 is out of range; allowed 1e-09 <= learning_rate <= 100"):
        c.set_parameter("learning_rate", 500.0)
    with pytest.raises(ValueError, match="torque_limit_nm is not a run-time parameter"):
        c.set_parameter("torque_limit_nm", 1.0)
    assert c.config == CONFIG
    assert c.set_parameter("learning_rate", 0.5) is True and c.config.learning_rate == 0.5


def test_fixed_constant_that_does_not_fit_is_refused_unchanged():
    c = FixedController(dataclasses.replace(CONFIG, c2b=1e6))
    params = c.params
    with pytest.raises(ValueError, match="q \\* c2b"):
        c.set_parameter("q", 1e6)
    assert c.params is params and c.config.q == CONFIG.q


@pytest.mark.parametrize("kind", [FixedController, FloatController])
def test_reset_weights_restores_the_weights_given_at_construction(kind):
    start = initial_weights(CONFIG)
    start = Weights(start.hidden * 0.5 + 0.1, start.output * 2.0 - 0.1)
    c = kind(CONFIG, start.copy())  # the float twin learns in place in the object it was given
    reference = kind(CONFIG, start.copy()).telemetry()["weight_crc32"]
    c.enable()
    _torques(c, _drive(2, 300))
    assert c.telemetry()["weight_crc32"] != reference
    assert c.reset_weights() is False  # RUN
    c.disable()
    assert c.reset_weights() is True
    assert c.telemetry()["weight_crc32"] == reference
    assert (c.weights.hidden == kind(CONFIG, start.copy()).weights.hidden).all()


def test_reset_weights_in_fault_repairs_a_checksum_fault():
    c = FixedController(CONFIG)
    c.enable()
    c.w_hidden_qw[0] ^= 1  # a forward weight: the first step (not a learning one) reads it
    assert c.step(Measurement(0, (0,), 0)).state == ControllerState.FAULT
    assert c.telemetry()["fault_code"] == FaultCode.WEIGHT_CHECKSUM
    assert c.reset_weights() is True
    c.reset()
    c.enable()
    assert c.step(Measurement(0, (0,), 0)).state == ControllerState.RUN


def test_baseline_takes_cost_weights_only_and_has_no_weights():
    b = BaselineController(CONFIG, BaselineGains(1.0, 0.1))
    assert b.set_parameter("q", 4.0) is True and b.config.q == 4.0
    with pytest.raises(ValueError, match="no run-time parameter 'learning_rate'"):
        b.set_parameter("learning_rate", 0.2)
    b.enable()
    assert b.set_parameter("r", 4.0) is False and b.config.r == CONFIG.r
    assert b.reset_weights() is False


# -- the C port against the Python model -------------------------------------------------------
def _commands(c, py, op: str, *args) -> None:
    assert getattr(c, op)(*args) == getattr(py, op)(*args)


def test_c_and_python_identical_through_parameter_changes_and_weight_reset():
    trained = initial_weights(CONFIG)
    trained = Weights(trained.hidden * 1.5, trained.output - 0.05)
    c, py = CController(CONFIG, trained), FixedController(CONFIG, trained)
    phases = [
        ([], 1000),
        ([("set_parameter", "learning_rate", 0.7)], 10),          # refused in RUN by both
        ([("disable",), ("set_parameter", "learning_rate", 0.7), ("set_parameter", "q", 3.0),
          ("set_parameter", "c2b", -0.8), ("set_parameter", "s", 0.0), ("enable",)], 1500),
        ([("reset_weights",)], 10),                                 # refused in RUN
        ([("disable",), ("reset_weights",), ("set_parameter", "r", 2.0), ("enable",)], 1500),
    ]
    drive = iter(_drive(3, sum(n for _, n in phases)))
    for commands, steps in phases:
        for op, *args in commands:
            _commands(c, py, op, *args)
        for _ in range(steps):
            m = next(drive)
            assert c.step(m) == py.step(m)
        assert c.telemetry() == py.telemetry()
        assert c.master_weights() == (py.m_hidden_qm, py.m_output_qm)
        assert c.gains() == {name: getattr(py.params, name) for name in RUNTIME_GAINS}
    assert py.params.learning_rate == FixedParams.from_config(dataclasses.replace(CONFIG, learning_rate=0.7)).learning_rate
    assert py.telemetry()["learn_steps"] > 2000


def test_c_refusals_match_the_model():
    c, py = CController(CONFIG), FixedController(CONFIG)
    for ctl in (c, py):
        ctl.enable()
        ctl.on_sensor_timeout()
    _commands(c, py, "set_parameter", "q", 2.0)
    assert c.set_parameter("q", 2.0) is False and c.gains()["half_q"] == FixedParams.from_config(CONFIG).half_q
    assert c.reset_weights() is True  # FAULT: the repair path
    with pytest.raises(ValueError, match="q = -1.0 is out of range"):
        c.set_parameter("q", -1.0)
