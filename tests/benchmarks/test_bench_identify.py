"""The 20-seed identification benchmark's goals (issue 22), under the ``long`` marker the default run skips:
f1, f2 within 2 %; hub inertia within 10 %; tip mass within 10 % or 5 g; Coulomb within 10 % or 0.2 % of the
torque limit; fit CPU time <= 60 s for a 60-s capture -- every goal on every seed; and the 95 % intervals cover
the true values in at least 90 % of the (parameter, seed) pairs."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SEEDS = range(20)
_ROWS: dict[int, dict] = {}


def _row(seed: int) -> dict:
    """``run_seed`` of ``seed``, once per session (the coverage test reuses the per-seed runs)."""
    if seed not in _ROWS:
        _ROWS[seed] = _bench().run_seed(seed, 60.0)
    return _ROWS[seed]


@pytest.mark.long
@pytest.mark.parametrize("seed", SEEDS)
def test_identification_goals(seed):
    row = _row(seed)
    assert all(row["goals"].values()), row["goals"]


@pytest.mark.long
def test_intervals_cover_the_truth_in_90_percent_of_pairs():
    covered = [v for seed in SEEDS for v in _row(seed)["covered"].values()]
    assert np.mean(covered) >= 0.9, f"coverage {np.mean(covered):.3f} of {len(covered)} (parameter, seed) pairs"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_identify", ROOT / "benchmarks" / "bench_identify.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_a_saved_fit_reads_back_for_converge_only(tmp_path):
    """``--save-fits`` / ``--converge-only``: the identified beam and torque-constant scale come back exactly; a file
    without the scale line is refused, naming the file."""
    bench = _bench()
    config, _ = bench.draw_rig(3)
    bench.save_fit(str(tmp_path), 3, config.beam, 0.9512345678901234)
    beam, scale = bench.load_fit(str(tmp_path), 3)
    assert beam == config.beam
    assert scale == 0.9512345678901234
    (tmp_path / "seed4.toml").write_text("length_m = 0.4\n")
    with pytest.raises(ValueError, match="seed4.toml"):
        bench.load_fit(str(tmp_path), 4)
