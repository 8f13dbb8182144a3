"""The learning supervisor (firmware_model/supervisor.py, flexctl_supervisor.c): bounds, trips, fallbacks.

Crafted drives cross each bound on purpose: a constant tip error makes the cost a known constant,
so the step the filtered cost crosses its bound follows in closed form; a learning rate that moves
the weights by far more than the norm bound allows trips the norm check on the first update. The
C must match the fixed-point model through trips, fallbacks and corrupted snapshots (ctypes); the
golden case ``supervisor_2gauge`` replays 20,000 such steps through the C (test_c_port.py).
"""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest

from firmware_model.c_controller import CController
from firmware_model.config import ENVELOPE_OFF, ControllerConfig
from firmware_model.fixed import to_float
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import Measurement
from firmware_model.network import weight_norm
from firmware_model.supervisor import SupervisorParams, cost_alpha
from firmware_model.weights import initial_weights

NORM_OFF, RISE_OFF = 1e4, 1e8
ERROR_RAD = 0.5
COUNTS = 16384
SETPOINT = round(ERROR_RAD * COUNTS / (2 * math.pi))  # hub at 0, tip gain 0: e_tip = the setpoint


def cost_config(**overrides) -> ControllerConfig:
    """J = 0.5 q e^2 exactly (r = s = 0, constant error, no strain): the cost filter's input is a constant."""
    base = dict(tip_gain_rad_per_count=(0.0,), q=1.0, r=0.0, s=0.0, learning_rate=1e-6, cost="paper",
                supervisor_weight_norm_max=NORM_OFF, supervisor_cost_rise_max=0.1, supervisor_cost_tau_s=0.1,
                supervisor_snapshot_s=10.0)
    return ControllerConfig(**(base | overrides))


def constant_error() -> Measurement:
    return Measurement(0, (0,), SETPOINT)


def run_until_freeze(controller, steps: int) -> int | None:
    """Steps (1-based) until the first supervisor freeze, None if none."""
    controller.enable()
    for k in range(1, steps + 1):
        controller.step(constant_error())
        if controller.telemetry()["supervisor_freezes"]:
            return k
    return None


@pytest.mark.parametrize("field,value", [
    ("supervisor_weight_norm_max", 0.0), ("supervisor_weight_norm_max", 2e4), ("supervisor_cost_rise_max", -1.0),
    ("supervisor_cost_tau_s", 0.001), ("supervisor_snapshot_s", float("nan")), ("supervisor_enabled", "yes"),
])
def test_bad_bounds_are_one_line_errors_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field) as err:
        ControllerConfig(**{field: value})
    assert "\n" not in str(err.value) and "allowed" in str(err.value)


def test_quantised_bounds() -> None:
    config = ControllerConfig(supervisor_weight_norm_max=7.5, supervisor_cost_rise_max=0.3, supervisor_cost_tau_s=0.5)
    p = SupervisorParams.from_config(config)
    assert p.norm_shift == 24 - 12 and p.norm_sq_limit == math.floor(7.5**2 * 2**24)
    assert p.cost_rise_limit_qs == round(0.3 * 2**20)
    assert p.cost_alpha.mant / 2**p.cost_alpha.shift == pytest.approx(1 - math.exp(-0.008 / 0.5), rel=1e-8)
    assert p.snapshot_steps == 250  # 2 s / 8 ms
    off = SupervisorParams.from_config(dataclasses.replace(config, supervisor_cost_rise_max=1e8))
    assert off.cost_rise_limit_qs == 2**33  # beyond any difference of two int32: the check is off


def test_fixed_norm_is_the_euclidean_norm_of_the_forward_weights() -> None:
    c = FixedController(ControllerConfig(init_weight_scale=2.0))
    norm = math.sqrt(c.supervisor.norm_sq(c)) / 2**12
    forward = [to_float(w, 24) for w in c.w_hidden_qw + c.w_output_qw]
    assert norm == pytest.approx(math.sqrt(sum(w * w for w in forward)), abs=2e-3)
    assert norm == pytest.approx(weight_norm(initial_weights(c.config)), abs=2e-3)


@pytest.mark.parametrize("kind", [FloatController, FixedController])
def test_cost_trend_trips_at_the_closed_form_step(kind) -> None:
    """Constant J = 0.5 e^2 from J_f = 0: J_f after n learning steps is J (1 - (1 - a)^n); the first n with
    J_f > rise trips. Learning runs from the second step on (the first has no previous step in RUN)."""
    config = cost_config()
    j, a, rise = 0.5 * ERROR_RAD**2, cost_alpha(config), config.supervisor_cost_rise_max
    n = math.floor(math.log(1 - rise / j) / math.log(1 - a)) + 1
    e = SETPOINT * 2 * math.pi / COUNTS  # the error the counts give
    assert abs(0.5 * e * e - j) < 1e-4
    got = run_until_freeze(kind(config), 200)
    assert got is not None and abs(got - (n + 1)) <= (0 if kind is FloatController else 1)


@pytest.mark.parametrize("kind", [FloatController, FixedController])
def test_switched_off_never_trips(kind) -> None:
    assert run_until_freeze(kind(cost_config(supervisor_enabled=False)), 200) is None


@pytest.mark.parametrize("kind", [FloatController, FixedController])
def test_norm_trip_freezes_and_falls_back_to_the_snapshot(kind) -> None:
    """A bound just above the initial norm and a huge learning rate: the first update trips; from that step
    on the controller runs the initial weights with learning frozen, exactly as one that never learned."""
    start = weight_norm(initial_weights(ControllerConfig()))
    config = ControllerConfig(tip_gain_rad_per_count=(0.0,), learning_rate=50.0, supervisor_weight_norm_max=start * 1.01,
                              **ENVELOPE_OFF)
    supervised, never = kind(config), kind(dataclasses.replace(config, learning_enabled=False))
    rng = random.Random(3)
    for c in (supervised, never):
        c.enable()
    for k in range(300):
        m = Measurement(rng.randint(-300, 300), (rng.randint(-500, 500),), rng.randint(-2000, 2000))
        assert supervised.step(m) == never.step(m), f"step {k}"
    t = supervised.telemetry()
    assert (t["supervisor_freezes"], t["supervisor_fallbacks"], t["supervisor_crc_mismatches"]) == (1, 1, 0)
    assert t["learning_enabled"] == 0 and t["weight_crc32"] == never.telemetry()["weight_crc32"]
    assert np.array_equal(supervised.weights.hidden, never.weights.hidden)


def test_fallback_restores_the_last_good_snapshot_not_the_initial_weights() -> None:
    """Learn (bounds off) past a snapshot, then tighten nothing but feed a constant error that trips the cost
    bound: the weights return to the masters of the last snapshot, which differ from the initial ones."""
    config = cost_config(learning_rate=0.05, supervisor_snapshot_s=0.08, supervisor_cost_rise_max=0.02)
    c = FixedController(config)
    c.enable()
    c.step(Measurement(0, (0,), 0))  # zero error: J = 0, no trip, snapshots every 10 learning steps
    for _ in range(25):
        c.step(Measurement(0, (0,), 5))
    snapshot = (list(c.supervisor.snapshot_hidden_qm), list(c.supervisor.snapshot_output_qm))
    assert snapshot != c.initial_masters and c.telemetry()["supervisor_freezes"] == 0
    while not c.telemetry()["supervisor_freezes"]:
        c.step(constant_error())
    assert (c.m_hidden_qm, c.m_output_qm) == snapshot
    assert c.telemetry()["supervisor_fallbacks"] == 1 and c.learning_enabled == 0


@pytest.mark.parametrize("kind", [FloatController, FixedController])
def test_corrupted_snapshot_falls_back_to_the_initial_weights(kind) -> None:
    c = kind(cost_config())
    if kind is FixedController:
        c.supervisor.snapshot_hidden_qm[0] ^= 1
    else:
        c.supervisor.snapshot_weights.hidden[0, 0] += 1e-9
    assert run_until_freeze(c, 200) is not None
    t = c.telemetry()
    assert (t["supervisor_fallbacks"], t["supervisor_crc_mismatches"]) == (0, 1)
    assert t["weight_crc32"] == kind(cost_config()).telemetry()["weight_crc32"]  # the initial weights
    c.set_learning(True)  # the snapshot was repaired by the fallback: the next trip restores it
    c.supervisor.cost_filtered = c.supervisor.cost_filtered_qs = 0
    c.step(constant_error())
    for _ in range(200):
        c.step(constant_error())
    assert c.telemetry()["supervisor_fallbacks"] == 1


LAW = dict(supervisor_fallback="fixed_gain", fallback_kp_nm_per_rad=1.5, fallback_kd_nm_s_per_rad=0.2,
           fallback_ks_nm_s_per_count=-3e-6)


@pytest.mark.parametrize("fallback", [{}, LAW], ids=["weights", "fixed_gain"])
def test_c_matches_python_through_trips_fallbacks_and_corrupted_snapshots(fallback) -> None:
    config = ControllerConfig(tip_gain_rad_per_count=(2e-4,), learning_rate=0.5, supervisor_weight_norm_max=3.0,
                              supervisor_cost_rise_max=0.05, supervisor_cost_tau_s=0.1, supervisor_snapshot_s=0.2,
                              **ENVELOPE_OFF, **fallback)
    py, c = FixedController(config), CController(config)
    for x in (py, c):
        x.enable()
    rng = random.Random(1)
    law_steps = 0
    for k in range(4000):
        if k % 300 == 0:
            for x in (py, c):
                x.set_learning(True)
        if k % 1700 == 5:
            py.supervisor.snapshot_hidden_qm[0] ^= 1
            c.corrupt_snapshot()
        m = Measurement(rng.randint(-3000, 3000), (rng.randint(-2000, 2000),), rng.randint(-3000, 3000))
        assert py.step(m) == c.step(m), f"step {k}"
        assert py.telemetry() == c.telemetry(), f"step {k}"
        law_steps += py.telemetry()["supervisor_law_active"]
    t = py.telemetry()
    assert t["supervisor_fallbacks"] >= 5 and t["supervisor_crc_mismatches"] >= 2
    assert (law_steps > 1000) == bool(fallback)


@pytest.mark.parametrize("kind", [FloatController, FixedController])
def test_fixed_gain_fallback_commands_the_fixed_law_until_learning_resumes(kind) -> None:
    """After a trip with supervisor_fallback = "fixed_gain" the command is the law's: constant tip error e,
    hub at rest, no strain: tau = kp e (Q15 of the limit, within one LSB of the closed form)."""
    config = cost_config(**LAW)
    c = kind(config)
    assert run_until_freeze(c, 200) is not None
    t = c.telemetry()
    assert t["supervisor_law_active"] == 1 and t["learning_enabled"] == 0
    e = SETPOINT * 2 * math.pi / COUNTS
    expected = 1.5 * e / config.torque_limit_nm * 32768
    for _ in range(5):
        assert abs(c.step(constant_error()).torque_q15 - expected) <= 1
    torque = c.step(constant_error()).torque_q15
    assert torque != network_output_q15(c)  # the law, not the network
    c.set_learning(True)  # the network commands again
    assert c.telemetry()["supervisor_law_active"] == 0
    assert c.step(constant_error()).torque_q15 == network_output_q15(c)


def network_output_q15(c) -> int:
    """The network's output of the last step as a Q15 command (what it would have commanded)."""
    if isinstance(c, FixedController):
        return c.o_q15
    return math.floor(c._o_prev * 32768 + 0.5)


def test_fixed_gain_fallback_needs_a_gain() -> None:
    with pytest.raises(ValueError, match="fallback_kp_nm_per_rad") as err:
        ControllerConfig(supervisor_fallback="fixed_gain")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("controller", ["fixed", "float"])
def test_default_bounds_never_trip_on_the_nominal_run(controller: str) -> None:
    """The shipped default closed loop (0.4 m beam, default reference) for 60 s: zero freezes (measured
    margins: docs/controller.md "Learning supervisor")."""
    from hil.core.settings import SimSettings
    from hil.studies.simulate import simulate

    result = simulate(SimSettings(controller=controller, duration_s=60.0))
    t = result.controller.telemetry()
    assert t["learn_steps"] if controller == "fixed" else True
    assert (t["supervisor_freezes"], t["supervisor_fallbacks"], t["supervisor_crc_mismatches"]) == (0, 0, 0)
    assert t["learning_enabled"] == 1


def test_default_bounds_trip_on_an_absurd_learning_rate() -> None:
    """learning_rate = 100: without the supervisor the weights run away (norm far beyond the bound); with it
    learning freezes, the weights fall back and their norm stays within the bound."""
    from hil.core.settings import SimSettings
    from hil.studies.simulate import simulate

    bound = ControllerConfig().supervisor_weight_norm_max
    runs = {on: simulate(SimSettings(controller="fixed", duration_s=10.0,
                                     controller_settings={"learning_rate": 100.0, "supervisor_enabled": on}))
            for on in (False, True)}
    assert runs[False].controller.telemetry()["weight_norm"] > 2 * bound
    t = runs[True].controller.telemetry()
    assert t["supervisor_freezes"] >= 1 and t["learning_enabled"] == 0 and t["weight_norm"] <= bound
