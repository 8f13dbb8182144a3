"""FloatController against docs/controller.md: first steps recomputed independently, learning,
state machine, checksum guard, counters, determinism."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from firmware_model.config import ENVELOPE_OFF, NETWORK_INPUTS, ControllerConfig
from firmware_model.float_controller import FloatController, quantise_torque
from firmware_model.interface import Command, ControllerState, FaultCode, Measurement
from firmware_model.weights import Weights, initial_weights

CONFIG = ControllerConfig(
    tip_gain_rad_per_count=(2e-4,), strain_offset_counts=(30,), init_weight_scale=0.5, learning_rate=0.3,
    q=0.8, r=1.1, s=0.3, c1b=0.9, c2b=1.2, velocity_estimator="tustin",  # the hand computation is Eq. 5
    **ENVELOPE_OFF,  # random drives far beyond a physical motion
    supervisor_enabled=False,  # ... whose cost trips the learning supervisor (tests/firmware_model/test_supervisor.py)
)


def doc_inputs(config: ControllerConfig, enc: int, adc: int, adc_prev: int, setpoint: int, v: float, tau_prev: float) -> np.ndarray:
    """Step 1-5 of docs/controller.md for one gauge, written independently of the controller."""
    rpc = 2 * math.pi / config.encoder_counts_per_rev
    hub, s0, yd = enc * rpc, adc - config.strain_offset_counts[0], setpoint * rpc
    tip = hub + config.tip_gain_rad_per_count[0] * s0
    sdot = (adc - adc_prev) / config.period_s
    raw = [math.sin(yd), math.cos(yd), math.sin(hub), math.cos(hub), v / config.velocity_scale_rad_s,
           s0 / config.strain_scale_counts, sdot / config.strain_rate_scale_counts_s,
           (yd - tip) / config.error_scale_rad, tau_prev / config.torque_limit_nm]
    return np.clip(raw, -1.0, 1.0)


def doc_forward(w: Weights, x: np.ndarray) -> tuple[np.ndarray, float]:
    h = np.tanh(w.hidden[:, :NETWORK_INPUTS] @ x + w.hidden[:, NETWORK_INPUTS])
    return h, float(np.tanh(w.output[:-1] @ h + w.output[-1]))


def test_two_run_steps_match_an_independent_computation() -> None:
    ctl = FloatController(CONFIG)
    w0 = initial_weights(CONFIG)
    ctl.enable()
    m0, m1 = Measurement(500, (400,), 2000), Measurement(520, (380,), 2000)

    cmd0 = ctl.step(m0)
    x0 = doc_inputs(CONFIG, 500, 400, 400, 2000, 0.0, 0.0)
    h0, o0 = doc_forward(w0, x0)
    assert cmd0.state == ControllerState.RUN
    assert cmd0.torque_q15 == math.floor(o0 * 32768 + 0.5)
    assert ctl.torque_nm == pytest.approx(CONFIG.torque_limit_nm * o0, rel=1e-13)
    assert np.array_equal(ctl.weights.hidden, w0.hidden)  # no learning on the first RUN step

    cmd1 = ctl.step(m1)
    rpc = CONFIG.rad_per_count
    tau_prev = cmd0.torque_q15 / 32768 * CONFIG.torque_limit_nm
    v1 = 2 * (520 - 500) * rpc / CONFIG.period_s  # Tustin's second sample from x0 = y0/T
    e1 = 2000 * rpc - (520 * rpc + 2e-4 * (380 - 30))
    dj = -CONFIG.q * CONFIG.c2b * e1 + CONFIG.r * tau_prev + CONFIG.s * CONFIG.c1b * v1
    d_o = dj * CONFIG.torque_limit_nm * (1 - o0**2)
    d_h = d_o * w0.output[:-1] * (1 - h0**2)
    lr = CONFIG.learning_rate
    w1 = Weights(w0.hidden - lr * np.outer(d_h, np.append(x0, 1.0)), w0.output - lr * d_o * np.append(h0, 1.0))
    assert np.allclose(ctl.weights.hidden, w1.hidden, rtol=0, atol=1e-14)
    assert np.allclose(ctl.weights.output, w1.output, rtol=0, atol=1e-14)
    x1 = doc_inputs(CONFIG, 520, 380, 400, 2000, v1, tau_prev)
    assert cmd1.torque_q15 == math.floor(doc_forward(w1, x1)[1] * 32768 + 0.5)
    t = ctl.telemetry()
    assert t["cost_j"] == pytest.approx(0.5 * (CONFIG.q * e1**2 + CONFIG.r * tau_prev**2 + CONFIG.s * v1**2))
    assert t["cost_j"] == pytest.approx(t["cost_tip"] + t["cost_torque"] + t["cost_velocity"])
    assert t["e_tip_rad"] == pytest.approx(e1) and t["v_hub_rad_s"] == pytest.approx(v1)
    assert t["weight_norm"] == pytest.approx(math.sqrt(np.sum(w1.hidden**2) + np.sum(w1.output**2)))


def sequence(seed: int, n: int = 200) -> list[Measurement]:
    rng = np.random.default_rng(seed)
    return [Measurement(int(rng.integers(-3000, 3000)), (int(rng.integers(-500, 500)),), 1500) for _ in range(n)]


def torques(config: ControllerConfig, measurements: list[Measurement]) -> list[int]:
    ctl = FloatController(config)
    ctl.enable()
    return [ctl.step(m).torque_q15 for m in measurements]


def test_deterministic_for_a_seed_and_seed_matters() -> None:
    ms = sequence(1)
    first = torques(CONFIG, ms)
    assert first == torques(CONFIG, ms)
    other = ControllerConfig(**{**CONFIG.__dict__, "weight_seed": 1})
    assert first != torques(other, ms)


def test_learning_off_keeps_weights_and_on_changes_them() -> None:
    frozen = FloatController(CONFIG)
    frozen.set_learning(False)
    frozen.enable()
    before = frozen.weights.copy()
    for m in sequence(2, 50):
        frozen.step(m)
    assert np.array_equal(frozen.weights.hidden, before.hidden) and np.array_equal(frozen.weights.output, before.output)
    frozen.set_learning(True)
    for m in sequence(3, 5):
        frozen.step(m)
    assert not np.array_equal(frozen.weights.hidden, before.hidden)


def test_learning_reduces_the_cost_on_a_static_plant() -> None:
    """Plant y_hub = y_tip = g * tau (a spring). J_k = 0.5 (Q (y_d - g tau_{k-1})^2 + R tau_{k-1}^2)
    is minimised at tau* = Q g y_d / (R + Q g^2); with C2B = g the rule descends it."""
    gain, yd = 1.5, 0.4
    config = ControllerConfig(encoder_counts_per_rev=2**24, q=1.0, r=1.0, s=0.0, c2b=gain, learning_rate=0.5, torque_limit_nm=0.5,
                              init_weight_scale=0.1, weight_seed=5)
    ctl = FloatController(config)
    ctl.enable()
    setpoint = round(yd / config.rad_per_count)
    costs = []
    for _ in range(600):
        ctl.step(Measurement(round(gain * ctl.tau_prev_nm / config.rad_per_count), (0,), setpoint))
        costs.append(ctl.telemetry()["cost_j"])
    tau_star = yd * gain / (1 + gain**2)
    j_star = 0.5 * ((yd - gain * tau_star) ** 2 + tau_star**2)
    assert costs[-1] < 0.6 * costs[1]
    assert costs[-1] == pytest.approx(j_star, rel=0.02)
    assert ctl.tau_prev_nm == pytest.approx(tau_star, rel=0.03)


def test_state_machine_and_zero_torque_outside_run() -> None:
    ctl = FloatController(CONFIG)
    m = Measurement(0, (30,), 5000)
    assert ctl.step(m) == Command(0, ControllerState.INIT)
    ctl.arm()
    assert ctl.step(m).state == ControllerState.READY
    ctl.enable()
    cmd = ctl.step(m)
    assert cmd.state == ControllerState.RUN and cmd.torque_q15 != 0
    ctl.disable()
    cmd = ctl.step(m)
    assert (cmd.torque_q15, cmd.state, ctl.torque_nm, ctl.tau_prev_nm) == (0, ControllerState.READY, 0.0, 0.0)
    ctl.enable()
    ctl.on_sensor_timeout()
    cmd = ctl.step(m)
    assert (cmd.torque_q15, cmd.state) == (0, ControllerState.FAULT)
    ctl.enable()  # latched
    assert ctl.step(m).state == ControllerState.FAULT
    t = ctl.telemetry()
    assert (t["fault_code"], t["sensor_timeouts"], t["faults"]) == (FaultCode.SENSOR_TIMEOUT, 1, 1)
    assert ctl.front_end.velocity.state is not None
    ctl.reset()
    assert ctl.front_end.velocity.state is None and ctl.front_end.strain_rate.previous is None
    assert ctl.step(m).state == ControllerState.READY
    assert ctl.telemetry()["fault_code"] == FaultCode.NONE


def test_weights_not_learned_outside_run_or_on_first_run_step() -> None:
    ctl = FloatController(CONFIG)
    before = ctl.weights.copy()
    for m in sequence(4, 10):
        ctl.step(m)
    ctl.enable()
    ctl.step(sequence(5, 1)[0])
    assert np.array_equal(ctl.weights.hidden, before.hidden)


def test_corrupted_weight_latches_checksum_fault() -> None:
    ctl = FloatController(CONFIG)
    ctl.enable()
    for m in sequence(6, 5):
        ctl.step(m)  # learning updates keep the stored checksum current
    assert ctl.telemetry()["state"] == ControllerState.RUN
    ctl.weights.hidden[2, 3] = np.nextafter(ctl.weights.hidden[2, 3], 0.0)
    cmd = ctl.step(sequence(7, 1)[0])
    assert (cmd.torque_q15, cmd.state) == (0, ControllerState.FAULT)
    assert ctl.telemetry()["fault_code"] == FaultCode.WEIGHT_CHECKSUM
    ctl.reset()  # the memory is still corrupt: the fault comes back
    assert ctl.step(sequence(7, 1)[0]).state == ControllerState.FAULT
    ctl.set_weights(ctl.weights.copy())
    ctl.reset()
    ctl.enable()
    assert ctl.step(sequence(7, 1)[0]).state == ControllerState.RUN


def test_clamp_and_input_clip_counters() -> None:
    w = initial_weights(CONFIG)
    w.output[-1] = 30.0  # o = tanh(~30) rounds to 1.0 -> 32768 -> clamped to 32767
    ctl = FloatController(CONFIG, w)
    ctl.enable()
    setpoint = round(2.5 / CONFIG.rad_per_count)  # e = 2.5 rad > error_scale_rad: input 7 clips
    for _ in range(3):
        cmd = ctl.step(Measurement(0, (30,), setpoint))
    assert cmd.torque_q15 == 32767
    t = ctl.telemetry()
    assert t["torque_clamps"] == 3
    assert t["saturations"] == 3


def test_quantise_torque_rounding_and_limits() -> None:
    assert quantise_torque(0.5) == (16384, False)
    assert quantise_torque(-0.5 / 32768) == (0, False)  # floor(-0.5 + 0.5) = 0
    assert quantise_torque(-1.5 / 32768) == (-1, False)
    assert quantise_torque(1.0) == (32767, True)
    assert quantise_torque(-1.0) == (-32768, False)


def test_truth_tip_source_and_wrong_weights_shape() -> None:
    config = ControllerConfig(tip_source="truth", learning_enabled=False)
    ctl = FloatController(config)
    ctl.enable()
    ctl.step(Measurement(0, (0,), 1000, tip_truth_counts=400))
    assert ctl.telemetry()["e_tip_rad"] == pytest.approx(600 * config.rad_per_count)
    with pytest.raises(ValueError, match="hidden units"):
        FloatController(ControllerConfig(hidden_units=4), initial_weights(CONFIG))


def test_save_and_load_weights_round_trip(tmp_path: Path) -> None:
    ctl = FloatController(CONFIG)
    ctl.enable()
    for m in sequence(8, 20):
        ctl.step(m)
    path = tmp_path / "w.npz"
    ctl.save_weights(path)
    loaded = Weights.load(path)
    assert np.array_equal(loaded.hidden, ctl.weights.hidden) and np.array_equal(loaded.output, ctl.weights.output)
    twin = FloatController(CONFIG, loaded)
    assert twin.telemetry()["weight_crc32"] == ctl.telemetry()["weight_crc32"]
