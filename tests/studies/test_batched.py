"""Batched closed loop: bit-identical to the one-run loop (trajectory and verdict), whatever the batch."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexsim.faults import Fault
from flexsim.params import BeamParams
from hil.core.plant import PlantConfig
from hil.core.settings import SimSettings
from hil.core.tuning_table import with_tuned
from firmware_model.network import weight_norm
from firmware_model.weights import Weights
from hil.studies.batched import (TABLE_REACH_COUNTS, BatchedLoop, member_of, sequential_dot_is_blas,
                                  shared_matrix_gemv_is_per_member, sin_cos_table)
from hil.studies.simulate import simulate

REFERENCE = "square:0.5:10"
DURATION_S = 30.0


def _settings(length_m: float, realistic: bool = False, seed: int = 0, **gains) -> SimSettings:
    plant = PlantConfig(beam=BeamParams(length_m=length_m), realistic_sensors=realistic, seed=seed)
    plant, gains, _ = with_tuned(plant, gains)
    return SimSettings(plant=plant, controller="float", controller_settings=gains, reference=REFERENCE,
                       duration_s=DURATION_S)


MIXED = (
    _settings(0.4),  # tuned: converges
    _settings(0.8, realistic=True, seed=3),  # strain noise from each gauge's own stream
    _settings(0.4, cost="paper", q=1.0, r=1.0, s=0.2, velocity_estimator="tustin"),  # the paper's law
    _settings(1.2, learning_rate=5.0),  # diverges: the envelope faults it
    _settings(0.4, realistic=True, seed=1, velocity_estimator="filtered", weight_seed=7),
)


@pytest.fixture(scope="module")
def batched() -> tuple[BatchedLoop, list]:
    loop = BatchedLoop([member_of(s) for s in MIXED], REFERENCE, record=True)
    return loop, loop.run(DURATION_S)


@pytest.fixture(scope="module")
def one_run() -> list:
    return [simulate(s) for s in MIXED]


@pytest.mark.parametrize("index", range(len(MIXED)))
def test_each_member_equals_its_one_run_loop_bit_for_bit(batched, one_run, index):
    loop, metrics = batched
    single = one_run[index].trajectory
    for name in ("tip_rad", "hub_rad", "torque_q15", "applied_torque_nm", "encoder_counts"):
        np.testing.assert_array_equal(getattr(loop.trajectory, name)[:, index], single.array(name), err_msg=name)
    np.testing.assert_array_equal(loop.trajectory.strain_adc[:, index], np.array(single.strain_adc, dtype=float))
    assert metrics[index].as_dict() == one_run[index].metrics.as_dict()


def test_the_diverging_member_trips_the_learning_supervisor_like_its_one_run_loop(batched, one_run):
    loop, _ = batched
    freezes = [r.controller.telemetry()["supervisor_freezes"] for r in one_run]
    assert freezes[3] >= 1 and list(loop.supervisor_freezes) == freezes


def test_the_mix_holds_converging_and_diverging_members(batched):
    _, metrics = batched
    verdicts = [m.verdict for m in metrics]
    assert "diverged" in verdicts and "converged" in verdicts
    loop, _ = batched
    assert loop.faulted[3] and not loop.frozen.any()


def test_results_do_not_depend_on_batch_size_or_order(batched):
    loop, metrics = batched
    order = [4, 1, 3]
    other = BatchedLoop([member_of(MIXED[i]) for i in order], REFERENCE, record=True)
    other_metrics = other.run(DURATION_S)
    for j, i in enumerate(order):
        np.testing.assert_array_equal(other.trajectory.tip_rad[:, j], loop.trajectory.tip_rad[:, i])
        assert other_metrics[j].as_dict() == metrics[i].as_dict()
    alone = BatchedLoop([member_of(MIXED[2])], REFERENCE)
    assert alone.run(DURATION_S)[0].as_dict() == metrics[2].as_dict()


def test_a_member_out_of_the_sensor_range_is_frozen_and_does_not_touch_the_others():
    settings = [_settings(0.4), _settings(0.4, weight_seed=1), _settings(0.4, weight_seed=2)]
    clean = BatchedLoop([member_of(s) for s in settings], REFERENCE, record=True)
    clean_metrics = clean.run(4.0)
    poisoned = BatchedLoop([member_of(s) for s in settings], REFERENCE, record=True)
    poisoned.x[0] = np.nan  # as if its state had blown up
    poisoned.x[2] = 1e7  # hub far beyond the encoder model's +-1e6 rad
    metrics = poisoned.run(4.0)
    assert poisoned.frozen.tolist() == [True, False, True]
    assert poisoned.frozen_at_s[0] == 0.0 and np.isnan(poisoned.frozen_at_s[1])
    assert metrics[0].verdict == metrics[2].verdict == "diverged"
    assert np.all(np.isnan(poisoned.trajectory.tip_rad[:, 0])) and np.all(poisoned.trajectory.torque_q15[:, 0] == 0)
    np.testing.assert_array_equal(poisoned.trajectory.tip_rad[:, 1], clean.trajectory.tip_rad[:, 1])
    assert metrics[1].as_dict() == clean_metrics[1].as_dict()


@pytest.mark.parametrize(("change", "field"), [
    (dict(controller="fixed"), "controller"),
    (dict(plant=PlantConfig(actuator_lag_s=0.001)), "actuator_lag_s"),
    (dict(plant=PlantConfig(encoder_faults=(Fault("dropout", 1.0, 2.0),))), "encoder_faults"),
    (dict(plant=PlantConfig(beam=BeamParams(coulomb_friction_nm=0.05, static_friction_nm=0.06))), "coulomb_friction_nm"),
    (dict(plant=PlantConfig(torque_constant_scale=0.9)), "torque_constant_scale"),
    (dict(plant=PlantConfig(gauge_gain_scale=1.01)), "gauge_gain_scale"),
    (dict(plant=PlantConfig(gauge_offset_drift_counts_s=0.05)), "gauge_offset_drift_counts_s"),
])
def test_what_the_batched_loop_does_not_model_is_refused_by_name(change, field):
    settings = dataclasses.replace(SimSettings(controller="float", duration_s=1.0), **change)
    with pytest.raises(ValueError, match=field):
        member_of(settings)


def test_members_of_different_shapes_cannot_share_a_batch():
    two_gauges = SimSettings(plant=PlantConfig(gauge_xi=(0.05, 0.55)), controller="float")
    with pytest.raises(ValueError, match="gauges"):
        BatchedLoop([member_of(SimSettings(controller="float")), member_of(two_gauges)], REFERENCE)


def _thousand() -> list[SimSettings]:
    """1,000 mixed members: three lengths, ideal and noisy gauges, the three estimators, both costs, seeds."""
    estimators = ("observer", "tustin", "filtered")
    return [dataclasses.replace(
        _settings((0.4, 0.8, 1.2)[i % 3], realistic=i % 2 == 1, seed=i, weight_seed=i,
                  velocity_estimator=estimators[i // 3 % 3], **({"cost": "paper"} if i % 5 == 0 else {})),
        duration_s=3.0) for i in range(1000)]


def test_members_of_a_batch_of_1000_equal_their_one_run_loops_bit_for_bit():
    settings = _thousand()
    loop = BatchedLoop([member_of(s) for s in settings], REFERENCE, record=True)
    metrics = loop.run(3.0)
    for index in (0, 1, 2, 5, 13, 314, 500, 777, 998, 999):
        single = simulate(settings[index])
        for name in ("tip_rad", "hub_rad", "torque_q15", "applied_torque_nm", "encoder_counts"):
            np.testing.assert_array_equal(getattr(loop.trajectory, name)[:, index], single.trajectory.array(name),
                                          err_msg=f"member {index}: {name}")
        np.testing.assert_array_equal(loop.trajectory.strain_adc[:, index],
                                      np.array(single.trajectory.strain_adc, dtype=float))
        np.testing.assert_array_equal(loop.w_hidden[index], single.controller.weights.hidden)
        assert metrics[index].as_dict() == single.metrics.as_dict()


def test_members_with_plant_changes_equal_their_one_run_loops_bit_for_bit():
    from flexsim.plant_change import PlantChange

    payload = PlantChange.of(10.0, {"tip_mass_kg": 0.1})
    stiffness = PlantChange.of(2.0, {"youngs_modulus_pa": 60e9, "modal_damping": 0.01}, ramp_s=6.0)
    settings = [dataclasses.replace(s, duration_s=16.0, plant=dataclasses.replace(s.plant, plant_changes=changes))
                for s, changes in ((MIXED[0], (payload,)), (MIXED[1], (stiffness, payload)), (MIXED[4], ()))]
    loop = BatchedLoop([member_of(s) for s in settings], REFERENCE, record=True)
    metrics = loop.run(16.0)
    for index, s in enumerate(settings):
        single = simulate(s)
        assert len(single.plant.changes_applied) == (1, 25, 0)[index]
        np.testing.assert_array_equal(loop.trajectory.tip_rad[:, index], single.trajectory.array("tip_rad"))
        np.testing.assert_array_equal(loop.trajectory.strain_adc[:, index], np.array(single.trajectory.strain_adc, dtype=float))
        assert metrics[index].as_dict() == single.metrics.as_dict()


@pytest.mark.parametrize("field", ["torque_constant_scale", "gauge_gain_scale", "coulomb_friction_nm"])
def test_plant_changes_the_batched_loop_does_not_model_are_refused_by_name(field):
    from flexsim.plant_change import PlantChange

    change = PlantChange.of(1.0, {field: 0.9 if field != "coulomb_friction_nm" else 0.0})
    settings = SimSettings(controller="float", duration_s=2.0, plant=PlantConfig(plant_changes=(change,)))
    with pytest.raises(ValueError, match=f"plant_changes sets {field}: the batched loop"):
        member_of(settings)


def _assert_equal_to_one_run(loop: BatchedLoop, metrics: list, settings: list[SimSettings], index: int) -> None:
    single = simulate(settings[index])
    for name in ("tip_rad", "hub_rad", "torque_q15", "applied_torque_nm", "encoder_counts"):
        np.testing.assert_array_equal(getattr(loop.trajectory, name)[:, index], single.trajectory.array(name),
                                      err_msg=f"member {index}: {name}")
    np.testing.assert_array_equal(loop.w_hidden[index], single.controller.weights.hidden)
    np.testing.assert_array_equal(loop.w_output[index], single.controller.weights.output)
    assert metrics[index].as_dict() == single.metrics.as_dict()
    assert loop.supervisor_freezes[index] == single.controller.telemetry()["supervisor_freezes"]


CONTROLLER_KINDS = [
    {"cost": "paper", "velocity_estimator": "tustin"},
    {"cost": "paper", "velocity_estimator": "filtered", "tip_source": "truth"},
    {"cost": "extended", "velocity_estimator": "observer", "tip_source": "truth"},
    {"cost": "extended", "velocity_estimator": "tustin", "velocity_weight": "2s/T", "s": 0.0005},
    {"cost": "extended", "learning_enabled": False},
    {"cost": "paper", "supervisor_enabled": False},
    {"cost": "extended", "supervisor_enabled": False, "learning_rate": 5.0},  # diverges unwatched: the envelope
]


def test_every_controller_kind_in_one_batch_equals_its_one_run_loop():
    settings = [_settings(0.4, weight_seed=i, **kind) for i, kind in enumerate(CONTROLLER_KINDS)]
    settings = [dataclasses.replace(s, duration_s=12.0) for s in settings]
    loop = BatchedLoop([member_of(s) for s in settings], REFERENCE, record=True)
    metrics = loop.run(12.0)
    assert {m.verdict for m in metrics} == {"too short", "diverged"}  # 12 s: two complete steps, not three
    for index in range(len(settings)):
        _assert_equal_to_one_run(loop, metrics, settings, index)


def test_the_hub_sine_by_table_and_beyond_it_equals_the_one_run_loop():
    """Three encoder resolutions in one batch (three tables side by side); at 2**22 counts per revolution the
    table reaches 2**16 counts (0.1 rad) and the 0.5-rad steps leave it: those values are computed."""
    settings = [dataclasses.replace(s, plant=dataclasses.replace(s.plant, encoder_counts_per_rev=cpr), duration_s=12.0)
                for s, cpr in ((_settings(0.4), 16384), (_settings(0.4, weight_seed=1), 4096),
                               (_settings(0.4, weight_seed=2), 2**22))]
    loop = BatchedLoop([member_of(s) for s in settings], REFERENCE, record=True)
    metrics = loop.run(12.0)
    assert np.abs(loop.trajectory.encoder_counts[:, 2]).max() > TABLE_REACH_COUNTS
    assert np.abs(loop.trajectory.encoder_counts[:, :2]).max() < TABLE_REACH_COUNTS
    for index in range(len(settings)):
        _assert_equal_to_one_run(loop, metrics, settings, index)


def test_the_sin_cos_table_holds_math_sin_and_cos_of_each_count():
    table = sin_cos_table(2.0 * np.pi / 4096, 50)
    counts = range(-50, 51)
    assert table[0].tolist() == [math.sin(c * (2.0 * np.pi / 4096)) for c in counts]
    assert table[1].tolist() == [math.cos(c * (2.0 * np.pi / 4096)) for c in counts]


def test_a_weight_norm_trip_is_decided_as_the_one_run_supervisor_decides():
    """Norm limits just above the initial norm (the bound of the norm reaches them at once: the norm is computed),
    and far above it (the bound decides alone); the bound stays above the norm throughout."""
    initial = weight_norm(member_of(_settings(0.4)).weights)
    limits = (initial * 1.0005, initial * 1.01, initial * 1.05, 30.0)
    settings = [dataclasses.replace(_settings(0.4, supervisor_weight_norm_max=limit, supervisor_cost_rise_max=1e6,
                                              learning_rate=0.5), duration_s=12.0) for limit in limits]
    loop = BatchedLoop([member_of(s) for s in settings], REFERENCE, record=True)
    metrics = loop.run(12.0)
    assert loop.supervisor_freezes[0] >= 1 and loop.supervisor_freezes[3] == 0
    norms = [weight_norm(Weights(loop.w_hidden[i], loop.w_output[i])) for i in range(len(limits))]
    assert np.all(loop._norm_bound >= norms)
    for index in range(len(settings)):
        _assert_equal_to_one_run(loop, metrics, settings, index)


def test_two_gauges_and_the_per_member_products_equal_the_one_run_loop(monkeypatch):
    """Two gauges (the strain rows are a matrix product: per member) and, with the batch-last dot products and
    the shared plant products refused (as on a BLAS that sums in another order), the per-member products."""
    two = [dataclasses.replace(s, plant=dataclasses.replace(s.plant, gauge_xi=(0.05, 0.55)), duration_s=12.0)
           for s in (_settings(0.4), _settings(0.8, realistic=True, seed=2, weight_seed=3))]
    one = [dataclasses.replace(MIXED[i], duration_s=12.0) for i in (0, 1, 4)]
    for settings, sequential in ((two, True), (one, False)):
        monkeypatch.setattr("hil.studies.batched.sequential_dot_is_blas", lambda length, answer=sequential: answer)
        monkeypatch.setattr("hil.studies.batched.shared_matrix_gemv_is_per_member",
                            lambda states, rows, answer=sequential: answer)
        loop = BatchedLoop([member_of(s) for s in settings], REFERENCE, record=True)
        assert loop._sequential_outputs is False and (loop._plant_groups is None) is not sequential
        metrics = loop.run(12.0)
        for index in range(len(settings)):
            _assert_equal_to_one_run(loop, metrics, settings, index)


@pytest.mark.parametrize("length", [6, 16])
def test_the_sequential_dot_check_agrees_with_numpy_dot_on_other_vectors(length):
    """``sequential_dot_is_blas`` against a Python loop's sum on fresh random pairs (6: the plant's states, summed
    one by one by OpenBLAS's x86-64 ddot; 16: its vector kernel's length); a one-gauge batch uses the check."""
    rng = np.random.default_rng(100 + length)
    pairs = rng.normal(size=(64, 2, length)) * np.exp(rng.uniform(-10.0, 10.0, (64, 2, length)))
    sums = []
    for row, x in pairs:
        total = 0.0
        for r, v in zip(row.tolist(), x.tolist()):
            total += r * v
        sums.append(total)
    assert sequential_dot_is_blas(length) == all(float(row @ x) == total for (row, x), total in zip(pairs, sums))
    loop = BatchedLoop([member_of(s) for s in MIXED[:2]], REFERENCE)
    assert loop._sequential_outputs == sequential_dot_is_blas(loop.n_states)


def test_members_sharing_a_plant_advance_together_and_equal_their_one_run_loops():
    """Two plants shared by two members each and one alone (three groups); and the shared product checked
    against one product per member at this machine's BLAS."""
    settings = [dataclasses.replace(s, duration_s=6.0) for s in
                (_settings(0.4), _settings(0.8, weight_seed=1), _settings(0.4, weight_seed=2, cost="paper"),
                 _settings(1.2, weight_seed=3), _settings(0.8, realistic=True, seed=4))]
    loop = BatchedLoop([member_of(s) for s in settings], REFERENCE, record=True)
    if loop._plant_groups is not None:
        assert sorted(len(m) for m, _ in loop._plant_groups) == [1, 2, 2]
    metrics = loop.run(6.0)
    for index in range(len(settings)):
        _assert_equal_to_one_run(loop, metrics, settings, index)
    rng = np.random.default_rng(9)
    phi, x = rng.normal(size=(6, 6)), rng.normal(size=(301, 6))
    shared = np.array([x @ phi[j] for j in range(6)]).T
    assert shared_matrix_gemv_is_per_member(6, 301) == (shared.tobytes() == np.array([phi @ r for r in x]).tobytes())
