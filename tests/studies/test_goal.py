"""The goal study: its scoring on a run that must pass and one that must fail; the 1,000-s goal under ``long``."""

import json

import pytest

from hil.core.tuning_table import tuned_entry
from hil.studies.goal import GoalRow, RunScore, goal_row, row_from_dict, score
from hil.studies.tune import learning_run


def test_settling_bound_is_twice_the_lqr_unless_the_law_cannot_reach_it():
    fast = GoalRow(0.4, 1, {}, law_settling_s=0.9, lqr_settling_s=0.5)
    slow = GoalRow(2.0, 1, {}, law_settling_s=9.0, lqr_settling_s=1.5)
    assert (fast.settling_bound_s, fast.bound_kind) == (1.0, "2x LQR")
    assert slow.settling_bound_s == pytest.approx(10.8) and slow.bound_kind == "1.2x law"


def test_goal_is_missed_when_one_seed_overshoots():
    good = RunScore(True, True, 2.0, 0.9)
    row = GoalRow(0.4, 1, {}, 0.9, 0.5, seeds=[good, good])
    assert row.goal_met
    row.seeds.append(RunScore(True, True, 12.0, 0.9))
    assert not row.goal_met


@pytest.mark.slow
def test_a_frozen_random_network_scores_as_not_converged():
    entry = tuned_entry(0.4)
    result = learning_run(0.4, entry.gauges, entry.controller_settings | {"learning_enabled": False}, 40.0)
    run = score(result, tail_s=40.0)
    assert not run.converged and not run.holds


@pytest.mark.long
def test_goal_at_0_4_m_over_1000_s():
    row = goal_row(0.4, 1000.0, seeds=5, robustness=True)
    assert row.goal_met, row.as_dict()


def test_a_row_survives_its_json_form():
    row = GoalRow(0.4, 1, {"q": 0.3}, 0.9, 0.5, seeds=[RunScore(True, False, 2.0, None)],
                  variants={"EI x0.8": RunScore(True, True, 1.0, 0.8)}, undamped=None, float_fixed_rms_pct=0.3,
                  design={"full_state_modes": 3, "lqr_tip_weight": 17.8})
    back = row_from_dict(json.loads(json.dumps(row.as_dict())))
    assert back == row and back.goal_met == row.goal_met


def test_full_state_settling_bound_is_both_lqr_bounds():
    """1.2 x its own law (the observer-based LQR) and 2 x the true-state LQR, whichever is tighter."""
    row = GoalRow(0.8, 1, {}, law_settling_s=1.0, lqr_settling_s=0.7, cost="full-state")
    assert row.settling_bound_s == pytest.approx(1.2)
    assert GoalRow(0.8, 1, {}, 2.0, 0.7, cost="full-state").settling_bound_s == pytest.approx(1.4)
    assert GoalRow(0.8, 1, {}, 2.0, 0.7).settling_bound_s == pytest.approx(2.4)  # extended: 1.2 x law beyond 2 x LQR


def test_full_state_bound_takes_the_law_run_over_the_analysis():
    """The observer-based LQR run directly (``law_run``) sets the 1.2 x bound when it is there."""
    run = RunScore(True, True, 4.0, 0.9)
    row = GoalRow(0.8, 1, {}, law_settling_s=2.0, lqr_settling_s=0.7, seeds=[run], cost="full-state", law_run=run)
    assert row.settling_bound_s == pytest.approx(1.08)
    back = row_from_dict(json.loads(json.dumps(row.as_dict())))
    assert back == row
