"""The fit against an emulated rig drawn at random (benchmarks/bench_identify.draw_rig), short captures."""

import importlib.util
from pathlib import Path

import pytest

from flexsim.excitation import design_excitation
from flexsim.identification import simulate_capture, _nrmse
from flexsim.model import build_model

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("bench_identify", ROOT / "benchmarks" / "bench_identify.py")
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)


def test_fit_model_with_the_true_values_reproduces_the_rig():
    """The fit's closed-loop simulation (time-stepping friction) against the plant (exact stick-slip)."""
    import numpy as np

    from hil.rig.identify import run_in_process

    config, truth = bench.draw_rig(3)
    plan = design_excitation(bench.guess_beam(), 30.0)
    controller = run_in_process(config, plan)
    counts = np.array([r[0] for r in controller.records])
    hub, _ = simulate_capture([config.beam], np.array([bench.TORQUE_CONSTANT_SCALE]), plan, config.gauge_xi, len(counts))
    measured = (counts + 0.5) * 2 * np.pi / config.encoder_counts_per_rev
    assert _nrmse(measured, hub[0]) < 0.05


@pytest.mark.parametrize("seed", [1, 2])
def test_random_rig_frequencies_within_2_percent(seed):
    row = bench.run_seed(seed, 40.0)
    assert row["passed_validation"]
    assert all(abs(e) <= 0.02 for e in row["frequency_errors"]), row["frequency_errors"]
