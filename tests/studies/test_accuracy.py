"""hil.studies.accuracy / hil.studies.accuracy_report: open-loop agreement computed independently, the sweep's trend,
the JSON keys and types, the one-LSB kick and the sweep's bookkeeping."""

import dataclasses
import math

import numpy as np
import pytest

from firmware_model.config import FixedFormats
from firmware_model.fixed_controller import FixedController
from firmware_model.float_controller import FloatController
from firmware_model.interface import Measurement
from firmware_model.weights import initial_weights
from flexsim.params import BeamParams
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings, prepare
from hil.studies.accuracy import accuracy_report
from hil.studies.accuracy_compare import ErrorStats, open_loop_comparison, recorded_measurements, run_loop
from hil.studies.accuracy_report import report_json
from hil.studies.accuracy_sweep import SweepPoint, formats_with, smallest_bits, sweep_point, sweep_reference
from hil.studies.simulate import simulate

FROZEN_TOLERANCE_LSB = 2
LEARNING_TOLERANCE_LSB = 4
"""docs/fixed-point.md: same weights and inputs, torque within 1 LSB frozen / 3 LSB learning (tests allow 2 / 4)."""

DAMPED = SimSettings(  # converges in float: small fixed-vs-float differences are not amplified by the loop
    plant=PlantConfig(beam=BeamParams(length_m=0.4, modal_damping=0.2, hub_friction_nms=0.3), torque_limit_nm=2.0),
    controller="float",
    controller_settings={"q": 1.0, "r": 1.0, "s": 0.2, "learning_rate": 0.02, "init_weight_scale": 0.5},
    reference="square:0.5:2",
    duration_s=3.0,
)
"""Every setting the tests' numbers depend on is given here, none taken from today's defaults."""


class Recorder:
    """Wraps a controller and keeps every measurement it is given."""

    def __init__(self, inner):
        self.inner = inner
        self.measurements: list[Measurement] = []

    def step(self, measurement):
        self.measurements.append(measurement)
        return self.inner.step(measurement)

    def __getattr__(self, name):
        return getattr(self.inner, name)


def _recorded_run(settings):
    """The measurements a float controller saw in ``settings`` (captured at ``step``) and the trajectory."""
    from hil.studies.closed_loop import ClosedLoop

    parts = prepare(settings)
    recorder = Recorder(parts.controller)
    trajectory = ClosedLoop(parts.plant, recorder, parts.reference).run(settings.duration_s)
    return parts.config, recorder.measurements, trajectory


@pytest.fixture(scope="module")
def recorded():
    return _recorded_run(dataclasses.replace(DAMPED, duration_s=2.0))


def _torques(controller, measurements):
    controller.enable()
    return np.array([controller.step(m).torque_q15 for m in measurements])


def test_recorded_measurements_are_what_the_controller_saw(recorded):
    config, seen, trajectory = recorded
    assert recorded_measurements(trajectory, config.encoder_counts_per_rev) == seen


@pytest.mark.parametrize("learning, tolerance", [(False, FROZEN_TOLERANCE_LSB), (True, LEARNING_TOLERANCE_LSB)])
def test_open_loop_difference_within_the_stated_tolerance(recorded, learning, tolerance):
    config, seen, _ = recorded
    config = dataclasses.replace(config, learning_enabled=learning)
    weights = initial_weights(config)
    diff = _torques(FixedController(config, weights.copy()), seen) - _torques(FloatController(config, weights.copy()), seen)
    assert np.max(np.abs(diff)) <= tolerance
    assert np.count_nonzero(diff) > 0  # the comparison can fail: the twins are not bit-identical

    result = open_loop_comparison(config, weights, seen, learning)
    assert result.torque_lsb.max == np.max(np.abs(diff))
    assert result.torque_lsb.rms == pytest.approx(math.sqrt(np.mean(diff.astype(float) ** 2)))
    assert result.torque_nm.max == pytest.approx(result.torque_lsb.max * config.torque_limit_nm / 32768)
    if not learning:
        assert result.weight_diff_max <= 2.0**-40  # frozen: only the quantisation of the start (Q40 master)


@pytest.mark.parametrize("field", ["weight_frac_bits", "signal_frac_bits"])
def test_sweep_tip_difference_shrinks_as_bits_grow(field):
    float_tip = simulate(DAMPED).trajectory.array("tip_rad")  # independent of run_loop
    reference = sweep_reference(run_loop(DAMPED), len(float_tip), 0.5)
    assert np.array_equal(reference.tip_rad, float_tip)
    coarse, fine = (sweep_point(DAMPED, field, bits, reference) for bits in (8, 24))
    assert coarse.error is None and fine.error is None
    assert coarse.tip_rel.rms > 5.0 * fine.tip_rel.rms
    assert fine.tip_rel.rms < 0.01
    assert coarse.torque_lsb.rms > 5.0 * fine.torque_lsb.rms
    assert fine.torque_lsb.max <= LEARNING_TOLERANCE_LSB


def test_sweep_point_reports_an_invalid_format_instead_of_raising():
    reference = sweep_reference(run_loop(dataclasses.replace(DAMPED, duration_s=0.1)), 12, 0.5)
    point = sweep_point(DAMPED, "signal_frac_bits", 6, reference)
    assert point.error is not None and "signal_frac_bits" in point.error
    assert math.isnan(point.tip_rel.rms) and math.isnan(point.torque_lsb.rms) and not point.converged


def test_formats_with_moves_the_master_with_the_weights():
    assert formats_with("weight_frac_bits", 10, FixedFormats()) == FixedFormats(weight_frac_bits=10, master_frac_bits=26)
    assert formats_with("signal_frac_bits", 12, FixedFormats()).signal_frac_bits == 12
    with pytest.raises(ValueError, match="activation_frac_bits"):
        formats_with("activation_frac_bits", 12, FixedFormats())


def test_smallest_bits_needs_every_larger_point_good():
    def point(bits, converged):
        return SweepPoint("weight_frac_bits", bits, ErrorStats(0.0, 0.0), ErrorStats(0.0, 0.0), converged, 0)

    points = [point(8, True), point(10, False), point(12, True), point(14, True)]
    assert smallest_bits(points, lambda p: p.converged) == 12
    assert smallest_bits([point(8, False)], lambda p: p.converged) is None


def test_first_command_kick_moves_exactly_one_command_by_one_lsb():
    short = dataclasses.replace(DAMPED, duration_s=0.5)
    plain, kicked = run_loop(short), run_loop(short, kick=True)
    a, b = plain.trajectory.array("torque_q15"), kicked.trajectory.array("torque_q15")
    assert b[0] - a[0] == 1
    # afterwards the plant (not the controller's own state) carries the perturbation: small, not zero
    assert 0.0 < np.max(np.abs(kicked.trajectory.array("tip_rad") - plain.trajectory.array("tip_rad"))) < 1e-3


def test_report_json_keys_and_types():
    settings = dataclasses.replace(DAMPED, duration_s=1.0)
    data = report_json(accuracy_report(settings, [8, 24], 0.5, ["weight_frac_bits"]))
    floats = ("tanh_max_error_lsb", "tanh_rms_error_lsb", "sin_max_error_lsb", "cos_max_error_lsb",
              "open_loop_torque_max_error_lsb", "open_loop_torque_rms_error_lsb", "open_loop_torque_max_error_nm",
              "open_loop_learning_torque_max_error_lsb", "closed_loop_rms_tip_diff_rel", "closed_loop_max_tip_diff_rel",
              "closed_loop_sensitivity_rms_tip_diff_rel", "closed_loop_weight_diff_norm_max", "sweep_duration_s")
    for key in floats:
        assert isinstance(data[key], float), key
    assert isinstance(data["goal_met"], bool)
    for key in ("float_converged", "fixed_converged", "float_converged_sweep"):
        assert data[key] is None, key  # 1 s is too short for the verdict's 3 steps: not a pass, not a fail
    assert isinstance(data["fixed_saturations"], int) and isinstance(data["float_torque_clamps"], int)
    assert [(p["field"], p["bits"]) for p in data["sweep"]] == [("weight_frac_bits", 8), ("weight_frac_bits", 24)]
    for point in data["sweep"]:
        assert isinstance(point["rms_tip_diff_rel"], float) and point["converged"] is None
        assert isinstance(point["open_loop_torque_max_error_lsb"], float)
    assert set(data["smallest_converging_bits"]) == {"weight_frac_bits"}
    assert data["formats"]["weight_frac_bits"] == FixedFormats().weight_frac_bits
    assert data["open_loop_steps"] == round(1.0 / 0.008)
    assert 0.0 < data["tanh_max_error_lsb"] <= 1.0


def test_sweep_duration_longer_than_the_run_is_rejected():
    with pytest.raises(ValueError, match="sweep_duration_s"):
        accuracy_report(dataclasses.replace(DAMPED, duration_s=1.0), [8], 2.0)


def _limit_cycle_metrics():
    """Metrics of a tip that sits in a ±0.9 rad limit cycle around a square reference (60 s, 10-s steps)."""
    from hil.core.metrics import VerdictBasis, run_metrics

    t = np.arange(0.0, 60.0, 0.008)
    reference = np.where((t // 10) % 2 == 0, 0.5, 0.0)
    tip = reference + 0.9 * np.sin(2 * np.pi * 1.7 * t)
    return run_metrics(t, tip, reference, np.zeros_like(t), VerdictBasis(first_mode_hz=2.0, torque_limit_nm=2.0))


def test_the_goal_is_not_met_when_float_and_fixed_agree_on_a_limit_cycle():
    from hil.studies.accuracy import goal_shortfalls

    cycle = _limit_cycle_metrics()
    assert cycle.verdict == "not converged"
    found = goal_shortfalls(0.0, cycle, cycle)  # identical tips: 0 % difference, neither loop converged
    assert [f.split(" (")[0] for f in found] == ["float not converged", "fixed not converged"]
    assert "left the 2 % band" in found[0]


def test_the_goal_names_a_loop_too_short_to_judge_and_a_large_difference():
    from hil.studies.accuracy import goal_shortfalls

    cycle = _limit_cycle_metrics()
    short = dataclasses.replace(cycle, converged=None, verdict="too short", verdict_steps=None, verdict_window_s=None,
                                steps=cycle.steps[:2])
    found = goal_shortfalls(0.02, short, cycle)
    assert found[0] == "RMS tip difference 2 % > 1 % of the step"
    assert found[1].startswith("float too short (2 complete step(s), 3 needed; step 2: left the 2 % band")
    assert found[2].startswith("fixed not converged (step 4: ")
