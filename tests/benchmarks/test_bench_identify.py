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


@pytest.mark.slow
def test_beam_standstill_direction_converges_where_the_reference_sticks():
    """Seed 3 (Coulomb 0.4 % of the limit, modal damping 0.37 %), tuned on its TRUE beam, fixed point: with the
    compensation's standstill sign from the reference the hub sticks at a turn inside the deadbands while the tip
    rings (the dwell's peak-to-peak fails, 4.7-5.9 mrad measured); from the beam (``converge_run``'s default) it
    converges by the verdict (dwell peak-to-peak 0.1-1.0 mrad measured)."""
    bench = _bench()
    config, _ = bench.draw_rig(3)
    old = bench.converge_run(config.beam, config.beam, bench.TORQUE_CONSTANT_SCALE, "reference").metrics
    new = bench.converge_run(config.beam, config.beam, bench.TORQUE_CONSTANT_SCALE).metrics
    assert not old.converged
    assert any("peak-to-peak" in s.reason for s in old.steps if s.complete and not s.settled)
    assert new.converged
    last_old, last_new = ([s.dwell_peak_to_peak_rad for s in m.steps if s.complete][-3:] for m in (old, new))
    assert max(last_new) < 0.5 * min(last_old)


@pytest.mark.slow
def test_without_compensation_the_tuned_rig_is_judged_not_converged():
    """The must-fail case: seed 10 (Coulomb 4.8 % of the limit, static 1.3 x), tuned on its TRUE beam, compensation
    off (``converge_run``'s "off"): the learned law's torque at rest, Kp e, stays below the static friction up to
    |e| = Ts / Kp, far outside the 2 % band, so the hub sticks off the target and the verdict says not converged."""
    bench = _bench()
    config, _ = bench.draw_rig(10)
    metrics = bench.converge_run(config.beam, config.beam, bench.TORQUE_CONSTANT_SCALE, "off").metrics
    assert metrics.converged is False
    judged = [s for s in metrics.steps if s.complete][-3:]
    assert any("2 % band" in s.reason for s in judged if not s.settled), [s.reason for s in judged]


def test_converge_run_refuses_an_unknown_compensation():
    """``converge_run``'s compensation is one of ``COMPENSATIONS``: anything else stops before any tuning."""
    bench = _bench()
    config, _ = bench.draw_rig(0)
    with pytest.raises(ValueError, match="standstill_direction = 'wrong'"):
        bench.converge_run(config.beam, config.beam, bench.TORQUE_CONSTANT_SCALE, "wrong")
