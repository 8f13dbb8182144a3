"""``hil.studies.accuracy_capture``: fixed vs float through a recorded call stream equals the accuracy report's
open-loop comparison of the same measurements (a second path to the same numbers), and the stream's commands
(learning off, a sensor timeout) reach both twins."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hil.core.settings import SimSettings, prepare
from hil.studies.accuracy_capture import capture_comparison
from hil.studies.accuracy_compare import open_loop_comparison, recorded_measurements, run_loop

SETTINGS = SimSettings(controller="float", duration_s=4.0, reference="square:0.5:2")


@pytest.fixture(scope="module")
def measured():
    """(config, weights, measurements) of a 4-s float closed loop."""
    parts = prepare(SETTINGS)
    run = run_loop(SETTINGS)
    return parts.config, run.initial_weights, recorded_measurements(run.trajectory, parts.config.encoder_counts_per_rev)


@pytest.mark.parametrize("learning", [True, False])
def test_the_stream_comparison_is_the_open_loop_comparison(measured, learning):
    config, weights, measurements = measured
    config = dataclasses.replace(config, learning_enabled=learning)
    calls = [("enable", ()), *(("step", (m,)) for m in measurements)]
    stream = capture_comparison(config, weights, calls)
    open_loop = open_loop_comparison(config, weights, measurements, learning)
    assert stream.steps == len(measurements) == 500
    assert np.array_equal(stream.torque_diff_lsb, open_loop.torque_diff_lsb)
    assert stream.torque_lsb == open_loop.torque_lsb and stream.weight_diff_max == open_loop.weight_diff_max
    assert stream.torque_nm.max == pytest.approx(stream.torque_lsb.max * config.torque_limit_nm / 32768)
    assert 1 <= stream.torque_lsb.max <= 4  # the twins differ, within the accuracy report's open-loop tolerance


def test_the_streams_commands_reach_both_twins(measured):
    config, weights, measurements = measured
    half = len(measurements) // 2
    calls = [("enable", ()), *(("step", (m,)) for m in measurements[:half]), ("set_learning", (False,)),
             ("on_sensor_timeout", ()), *(("step", (m,)) for m in measurements[half:half + 10])]
    stream = capture_comparison(config, weights, calls)
    assert stream.steps == half + 10 and stream.state_differences == 0
    frozen_at = capture_comparison(config, weights, calls[:half + 2])
    assert stream.weight_diff_max == frozen_at.weight_diff_max  # learning off: the weights stayed as they were
    assert np.all(stream.torque_diff_lsb[half:] == 0)  # FAULT after the timeout: both command zero


def test_a_stream_without_a_step_is_refused(measured):
    config, weights, _ = measured
    with pytest.raises(ValueError, match="no step"):
        capture_comparison(config, weights, [("enable", ())])
