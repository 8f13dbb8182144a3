"""The 20-seed identification benchmark's goals (issue 22), under the ``long`` marker the default run skips:
f1, f2 within 2 %; hub inertia within 10 %; tip mass within 10 % or 5 g; Coulomb within 10 % or 0.2 % of the
torque limit; fit CPU time <= 60 s for a 60-s capture -- every goal on every seed."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.long
@pytest.mark.parametrize("seed", range(20))
def test_identification_goals(seed):
    spec = importlib.util.spec_from_file_location("bench_identify", ROOT / "benchmarks" / "bench_identify.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    row = bench.run_seed(seed, 60.0)
    assert all(row["goals"].values()), row["goals"]
