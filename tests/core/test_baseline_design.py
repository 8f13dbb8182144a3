"""Baseline gain design: stable designed loop at 0.4, 0.8, 1.2 m, checked by running the real
firmware ``BaselineController`` against the model discretised independently (cont2discrete)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from firmware_model.baseline import BaselineController, BaselineGains
from firmware_model.config import ControllerConfig
from firmware_model.interface import Measurement
from flexsim.gauge import tip_gains
from flexsim.model import build_model
from flexsim.params import BeamParams
from hil.core.baseline_design import SampledLoop, design_baseline_gains, max_spectral_radius

CPS = 3.2768e7  # counts per unit strain of the default StrainGauge chain
SETTLING_S = 12.0


def setup(length_m: float, estimator: str = "filtered") -> tuple[object, ControllerConfig]:
    model = build_model(BeamParams(length_m=length_m))
    gains = tuple(float(g) for g in tip_gains(model) / CPS)
    config = ControllerConfig(tip_gain_rad_per_count=gains, strain_offset_counts=(0,), velocity_estimator=estimator,
                              encoder_counts_per_rev=2**24)
    return model, config


def run_firmware(model: object, config: ControllerConfig, gains: BaselineGains, step_rad: float, duration_s: float) -> np.ndarray:
    """True tip angle per sample: ZOH plant (scipy) + ideal sensors + the firmware baseline."""
    ss = model.ss
    ad, bd, *_ = cont2discrete((ss.a, ss.b, ss.c, ss.d), config.period_s, method="zoh")
    hub, tip, strain = (ss.c[ss.output_index(n)] for n in ("hub_angle_rad", "tip_angle_rad", "strain_0"))
    controller = BaselineController(config, gains)
    controller.enable()
    setpoint = round(step_rad / config.rad_per_count)
    x = np.zeros(ss.n_states)
    tips = []
    for _ in range(int(round(duration_s / config.period_s))):
        m = Measurement(round(hub @ x / config.rad_per_count), (round(CPS * strain @ x),), setpoint)
        q15 = controller.step(m).torque_q15
        tips.append(tip @ x)
        x = ad @ x + bd[:, 0] * (q15 / 32768 * config.torque_limit_nm)
    return np.array(tips)


@pytest.mark.parametrize("length_m", [0.4, 0.8, 1.2])
def test_designed_loop_is_stable_and_the_firmware_settles(length_m: float) -> None:
    model, config = setup(length_m)
    gains = design_baseline_gains(model, config, CPS, step_rad=0.1, settling_time_s=SETTLING_S)
    rho = SampledLoop(model, config, CPS).spectral_radius(gains)
    assert rho <= max_spectral_radius(config.period_s, SETTLING_S) < 1.0
    tips = run_firmware(model, config, gains, 0.1, 1.5 * SETTLING_S)
    tail = tips[int(SETTLING_S / config.period_s):]
    assert np.max(np.abs(tail - 0.1)) < 0.02 * 0.1
    assert np.max(tips) < 0.1 * 1.5  # no wild overshoot


def test_sampled_loop_step_response_matches_firmware_run() -> None:
    model, config = setup(0.4)
    gains = BaselineGains(0.3, 0.1, 0.0)
    predicted, _ = SampledLoop(model, config, CPS).step_response(gains, 0.1, 2.0)
    simulated = run_firmware(model, config, gains, 0.1, 2.0)
    # the firmware quantises the encoder (2^24/rev), the ADC and the Q15 torque
    assert np.max(np.abs(predicted - simulated)) < 2e-3 * 0.1


def test_tustin_estimator_keeps_a_pole_at_minus_one() -> None:
    """Why the design refuses Tustin: ZOH-sampled undamped modes all have a zero at z = -1."""
    model, config = setup(0.8, "tustin")
    with pytest.raises(ValueError, match="velocity_estimator"):
        design_baseline_gains(model, config, CPS)
    ss = model.ss
    ad, bd, *_ = cont2discrete((ss.a, ss.b, ss.c, ss.d), config.period_s, method="zoh")
    for row in ss.c:  # every output's transfer function vanishes at z = -1
        value = row @ np.linalg.solve(-np.eye(ss.n_states) - ad, bd[:, 0])
        assert abs(value) < 1e-9 * np.linalg.norm(row) * np.linalg.norm(bd)


def test_bad_arguments() -> None:
    model, config = setup(0.4)
    with pytest.raises(ValueError, match="counts_per_strain"):
        design_baseline_gains(model, config, -1.0)
    with pytest.raises(ValueError, match="step_rad"):
        design_baseline_gains(model, config, CPS, step_rad=0.0)
    with pytest.raises(ValueError, match="settling_time_s"):
        design_baseline_gains(model, config, CPS, settling_time_s=math.inf)
