"""The tuner: its margins on the shipped settings, a law that must fail them, a short learning run per length."""

import math

import pytest

from hil.core.configure import controller_config_for
from hil.core.tuning_table import load_table, tuned_entry
from hil.studies.goal import GOAL_LENGTHS_M, score
from hil.studies.tune import (
    MAX_RADIUS,
    MIN_DAMPING,
    LawEvaluator,
    batched_rate_sweep,
    goal_plant_config,
    learning_run,
    step_period_s,
    sweep_learning_rate,
)

TABLE = {round(e.length_m, 3): e for e in load_table()}
MARGINS_MET_UP_TO_M = 0.8
"""Up to this length the tuned law meets every margin; beyond, |z| <= 0.995 is out of reach (docs/beyond-paper.md)."""


def _law(entry) -> tuple[float, float, float, float]:
    s = entry.controller_settings
    return s["q"], s["s"], s["strain_rate_weight"] * s["c3b"], s["tip_blend"]


def test_every_goal_length_is_shipped():
    assert sorted(TABLE) == list(GOAL_LENGTHS_M)


@pytest.mark.parametrize("length_m", GOAL_LENGTHS_M)
def test_the_shipped_law_has_the_margins_the_table_states(length_m):
    entry = TABLE[length_m]
    candidate = LawEvaluator(goal_plant_config(length_m, entry.gauges)).evaluate(*_law(entry))
    assert candidate.worst_radius == pytest.approx(entry.analysis["worst_radius"], abs=1e-9)
    assert candidate.worst_damping == pytest.approx(entry.analysis["worst_dominant_damping"], abs=1e-9)
    assert candidate.meets_margins == entry.analysis["meets_margins"]
    assert candidate.peak_demand_nm <= 2.0
    if length_m <= MARGINS_MET_UP_TO_M:
        assert candidate.worst_radius <= MAX_RADIUS and candidate.worst_damping >= MIN_DAMPING
        assert candidate.meets_margins
    else:
        assert candidate.worst_radius > MAX_RADIUS  # the documented miss, not a silent pass


def test_the_paper_default_law_fails_the_margins_at_0_4_m():
    # Q = R = 1, S = 0.2 on the tip error (the README default before tuning): unstable on the exact plant.
    candidate = LawEvaluator(goal_plant_config(0.4, 1)).evaluate(1.0, 0.2, 0.0, 1.0)
    assert candidate.worst_radius > 1.0
    assert not candidate.meets_margins


@pytest.mark.slow
@pytest.mark.parametrize("length_m", GOAL_LENGTHS_M)
def test_a_short_learning_run_from_random_weights_tracks(length_m):
    """Four steps from random weights: every judged step enters the 2 % band with <= 10 % overshoot; where the law
    meets its margins (up to 0.8 m) the verdict already holds. Longer beams learn for longer (bench_goal.py)."""
    entry = TABLE[length_m]
    duration_s = 2 * step_period_s(length_m)
    result = learning_run(length_m, entry.gauges, entry.controller_settings, duration_s, weight_seed=1)
    run = score(result, tail_s=duration_s)
    assert run.settling_time_s is not None, f"L = {length_m} m: a step never entered the 2 % band"
    assert run.overshoot_pct <= 10.0
    if length_m <= MARGINS_MET_UP_TO_M:
        assert run.converged, result.metrics.horizon


@pytest.mark.slow
def test_a_learning_run_with_an_untuned_law_does_not_converge():
    entry = TABLE[0.4]
    settings = entry.controller_settings | {"q": 1.0, "s": 0.2, "tip_blend": 1.0, "strain_rate_weight": 0.0}
    result = learning_run(0.4, entry.gauges, settings, 40.0, weight_seed=1)
    assert not score(result, tail_s=40.0).converged


def test_a_learning_runs_plant_takes_a_rigs_torque_constant():
    """``learning_run``'s plant overrides reach the plant: with torque constant 0.9 the applied torque is 0.9 times
    the commanded one (Q15 of the limit) wherever it is not saturated."""
    entry = TABLE[0.4]
    result = learning_run(0.4, entry.gauges, entry.controller_settings, 1.0, torque_constant_scale=0.9)
    tr = result.trajectory
    commanded = tr.array("torque_q15") / 32768.0 * result.plant.config.torque_limit_nm
    applied = tr.array("applied_torque_nm")
    moving = (abs(commanded) > 1e-3) & (abs(commanded) < 0.5 * result.plant.config.torque_limit_nm)
    assert result.plant.config.torque_constant_scale == 0.9
    assert moving.sum() > 10
    assert applied[moving] == pytest.approx(0.9 * commanded[moving], rel=1e-6, abs=1e-9)


def test_the_batched_rate_sweep_gives_the_one_run_loops_rows_and_choice():
    """The tuner's verification runs all rates in one batched float run: same verdicts, same tail RMS
    (up to the order of the mean's summation) and the same choice as one float run per rate."""
    entry = tuned_entry(0.4)
    settings = {k: v for k, v in entry.controller_settings.items() if k != "learning_rate"}
    rates = (0.05, 0.5, 5.0)  # the last one diverges
    best, rows = batched_rate_sweep(0.4, entry.gauges, settings, rates, 30.0)
    one_run = sweep_learning_rate(lambda lr: learning_run(0.4, entry.gauges, settings | {"learning_rate": lr}, 30.0,
                                                          controller="float"), rates, step_period_s(0.4))
    assert best == one_run[0]
    for (rate, converged, rms), (rate1, converged1, rms1) in zip(rows, one_run[1]):
        assert (rate, converged) == (rate1, converged1)
        assert rms == pytest.approx(rms1, rel=1e-12) or rms == rms1 == math.inf
    assert rows[-1][1] is not True  # the diverging rate is told apart


def test_full_state_tune_picks_among_the_best_linear_designs_by_their_law_runs():
    from hil.studies.fixed_point import fixed_point_law
    from hil.studies.tune import (
        FULL_STATE_DESIGN_KEYS,
        FULL_STATE_GRID,
        FULL_STATE_SIMULATED,
        LawEvaluator,
        goal_plant_config,
        linear_full_state_score,
        tune_full_state,
    )

    plant_config = goal_plant_config(0.2, 1)
    best = tune_full_state(plant_config)
    assert best.law is not None and best.law["cost"] == "full-state"
    assert best.law["full_state_modes"] == 1  # only the first mode of 0.2 m is below Nyquist (5 Hz; 92 Hz is not)
    evaluator = LawEvaluator(plant_config)
    design = [best.law[k] for k in FULL_STATE_DESIGN_KEYS]
    again = evaluator.evaluate_full_state(*design)
    assert again.settling_time_s == best.settling_time_s and again.worst_radius == best.worst_radius
    config = controller_config_for(evaluator.nominal, **{k: v for k, v in best.law.items() if k not in FULL_STATE_DESIGN_KEYS})
    assert fixed_point_law(config).state_gain[0] == pytest.approx(best.kp)
    assert best.law["lqr_tip_weight"] in FULL_STATE_GRID[1] and best.law["lqr_rate_weight"] in FULL_STATE_GRID[3]
    # the winner is one of the FULL_STATE_SIMULATED best of the linear ranking
    scores = sorted(linear_full_state_score(evaluator.evaluate_full_state(1, w, n, r))
                    for w in FULL_STATE_GRID[1] for n in FULL_STATE_GRID[2] for r in FULL_STATE_GRID[3])
    assert linear_full_state_score(best) <= scores[FULL_STATE_SIMULATED - 1]

def test_full_state_law_run_score_adds_the_late_variants_and_the_failed_runs():
    """Nominal worst settling of the last three steps + 0.1 s per % overshoot beyond 5 % + 100 s per run not converged
    + the worst variant's settling beyond the limit (hand-computed)."""
    from types import SimpleNamespace

    from hil.studies.tune import law_run_score

    def run(settling: list[float | None], overshoot: float = 2.0, converged: bool = True):
        steps = [SimpleNamespace(complete=True, settling_time_s=t, overshoot_pct=overshoot) for t in [9.0] + settling]
        return SimpleNamespace(metrics=SimpleNamespace(steps=steps, converged=converged))

    nominal = run([1.0, 1.5, 1.2], overshoot=8.0)
    assert law_run_score([nominal]) == pytest.approx(1.5 + 0.3)
    variants = [run([2.0, 4.0, 3.0]), run([6.5, 6.0, 5.0]), run([1.0, 1.0, 1.0], converged=False)]
    assert law_run_score([nominal, *variants], variant_limit_s=5.0) == pytest.approx(1.5 + 0.3 + 100.0 + 1.5)
    assert law_run_score([nominal, *variants]) == pytest.approx(1.5 + 0.3 + 100.0)
    assert law_run_score([nominal, run([1.0, None, 1.0])], variant_limit_s=5.0) == pytest.approx(1.8 + 95.0)


def test_full_state_holds_every_variant_needs_every_run_converged_and_the_variants_in_time():
    """Hand-built runs: a run not converged, or a variant's worst settling of the last three steps beyond the limit,
    fails; the nominal run's settling does not count against the limit."""
    from types import SimpleNamespace

    from hil.studies.tune import holds_every_variant

    def run(settling: list[float | None], converged: bool = True):
        steps = [SimpleNamespace(complete=True, settling_time_s=t, overshoot_pct=1.0) for t in [9.0] + settling]
        return SimpleNamespace(metrics=SimpleNamespace(steps=steps, converged=converged))

    nominal = run([6.0, 6.0, 6.0])
    assert holds_every_variant([nominal, run([4.0, 5.0, 3.0])], 5.0)
    assert not holds_every_variant([nominal, run([4.0, 5.1, 3.0])], 5.0)
    assert not holds_every_variant([nominal, run([1.0, None, 1.0])], 5.0)
    assert not holds_every_variant([nominal, run([1.0, 1.0, 1.0], converged=False)], 5.0)
    assert not holds_every_variant([run([1.0, 1.0, 1.0], converged=False)], 5.0)


def test_full_state_refined_gain_is_the_fixed_point_and_settles_the_variants_no_later(monkeypatch):
    """1.4 m, 3 modes, w = 17.8, q = 0.3 (the round-3 design that fails tip mass x 0.5): the refined candidate's
    fixed point is its stored gain, and the worst fine-band settling of the linear step over the four plant variants,
    recomputed here from each variant's own ``fixed_point_step``, is shorter than the LQR gain's."""
    from hil.studies import tune
    from hil.studies.fixed_point import fixed_point_law, fixed_point_step, settling_time

    monkeypatch.setattr(tune, "ROBUST_EVALUATIONS_K", 40)
    monkeypatch.setattr(tune, "ROBUST_EVALUATIONS", 20)
    evaluator = LawEvaluator(goal_plant_config(1.4, 1))
    start = evaluator.evaluate_full_state(3, 10**1.25, 1e-3, 0.3)
    refined = tune.refine_full_state(evaluator, start, 1.8)
    assert refined.law is not None and refined.law["robust_gain"] is not None

    def worst_fine_s(candidate) -> float:
        config = controller_config_for(evaluator.nominal, **tune._shippable(candidate.law))
        worst = 0.0
        for plant in evaluator.variants[:4]:
            step = fixed_point_step(plant, config, tune.STEP_RAD, evaluator.step_s)
            fine = settling_time(step.time_s, step.tip_rad, tune.STEP_RAD, tune.FINE_BAND)
            worst = max(worst, math.inf if fine is None else fine)
        return worst, config

    before, _ = worst_fine_s(start)
    after, config = worst_fine_s(refined)
    assert fixed_point_law(config).state_gain == pytest.approx(refined.law["robust_gain"], rel=1e-9)
    assert config.state_observer_l == refined.law["robust_observer_gain"]  # the refined observer gain ships
    assert after < before - 0.5


def _fine_settling_s(plant, config, duration_s: float) -> float:
    """Entry into +-0.5 % of the saturated linear step of ``config`` on ``plant`` [s], recomputed here."""
    from hil.studies import tune
    from hil.studies.fixed_point import fixed_point_step, settling_time

    step = fixed_point_step(plant, config, tune.STEP_RAD, duration_s)
    fine = settling_time(step.time_s, step.tip_rad, tune.STEP_RAD, tune.FINE_BAND)
    return math.inf if fine is None else fine


def test_full_state_nominal_excess_is_the_inner_band_beyond_the_bound_and_beyond_1_2_x_the_outer_entry():
    """Hand-computed: settling (2 %, 1.5 %, 2.5 %) = (1.5, 2.3, 1.5) s against a 1.8 s bound: 0.5 + (2.3 - 1.8)."""
    from hil.studies.tune import _nominal_excess_s, nominal_bound_s

    assert _nominal_excess_s((1.5, 2.3, 1.5), 1.8) == pytest.approx(0.5 + 0.5)
    assert _nominal_excess_s((1.5, 1.6, 1.4), 1.8) == 0.0
    assert _nominal_excess_s((1.5, 1.7, 1.4), 1.8) == pytest.approx(1.7 - 1.2 * 1.4)
    assert nominal_bound_s(1.0) == pytest.approx(0.9 * 2.0)


ROUND_10_GAIN_2_0_M = (3.589502395287124, -4.4077326541265895, 5.877898862294962, -5.092687708635324,
                       3.855605016949699, 0.04789761183421861, 0.17223406382917678, -0.41506722645270505)
"""The gain round 10's refinement shipped at 2.0 m (3 modes, w = 17.8, q = 0.3): its goal run on tip mass x 0.5 did
not converge (benchmarks/results/bench_goal_full_state.json of that round: 17.47 s)."""


def test_full_state_refinement_that_fails_its_linear_check_keeps_the_lqr_and_says_why(monkeypatch):
    """2.0 m, the round-10 design with the refined gain it shipped (``refine_full_state`` stubbed to return it): the
    refined gain is not adopted. The candidate keeps the LQR's weights, and its refinement record names tip mass x 0.5
    with the entry into +-0.5 % recomputed here from the refined gain's own step, beyond the step (20 s) less the
    verdict's dwell on that plant (max(3 s, 1.5 / f1))."""
    from hil.core.metrics import DWELL_MIN_S, DWELL_MODE_PERIODS
    from hil.studies import tune
    from hil.studies.fixed_point import fixed_point_law

    evaluator = LawEvaluator(goal_plant_config(2.0, 1))
    lqr = evaluator.evaluate_full_state(3, 10**1.25, 1e-3, 0.3)
    refined = evaluator.evaluate_full_state(3, 10**1.25, 1e-3, 0.3, robust_gain=ROUND_10_GAIN_2_0_M)
    monkeypatch.setattr(tune, "refine_full_state", lambda ev, candidate, bound: refined)
    kept = tune.adopt_refined(evaluator, lqr, 1.512)
    record = kept.law["refinement"]
    assert record["adopted"] is False and kept.law["robust_gain"] is None
    assert kept.law["state_weights"] == lqr.law["state_weights"]
    assert record["observer_lqr_settling_s"] == lqr.settling_time_s
    assert "tip mass x0.5" in record["reason"] and "refined gain not adopted" in record["reason"]
    light = evaluator.variants[2]
    assert light.config.beam.tip_mass_kg == pytest.approx(0.5 * evaluator.nominal.config.beam.tip_mass_kg)
    limit = 20.0 - max(DWELL_MIN_S, DWELL_MODE_PERIODS / light.model.natural_frequencies_hz[0])
    assert record["variant_limit_s"]["tip mass x0.5"] == pytest.approx(limit)
    config = controller_config_for(evaluator.nominal, **tune._shippable(refined.law))
    assert fixed_point_law(config).state_gain == pytest.approx(ROUND_10_GAIN_2_0_M, rel=1e-9)  # the fixed point is K
    assert record["variant_fine_settling_s"]["tip mass x0.5"] == pytest.approx(_fine_settling_s(light, config, 20.0))
    assert _fine_settling_s(light, config, 20.0) > limit
    # the same check on a gain that holds adopts it (the record's gain then ships)
    monkeypatch.setattr(tune, "check_refined", lambda ev, c, bound: {"adopted": True, "gain": c.law["robust_gain"]})
    adopted = tune.adopt_refined(evaluator, lqr, 1.512)
    assert adopted.law["robust_gain"] == pytest.approx(ROUND_10_GAIN_2_0_M)
    assert adopted.law["state_weights"] == refined.law["state_weights"] != lqr.law["state_weights"]


ROBUST_GAIN_1_4_M = (3.5923170411405314, -3.3391038813328975, 7.210686806431786, -2.8211058822290918,
                     2.346958444349279, 0.23088095130046102, 0.35334555983081284, -0.28239277657640977)
"""A gain the refinement found at 1.4 m (3 modes, w = 17.8, q = 0.3; 300 evaluations, nominal bound 1.84 s)."""


def test_full_state_refined_gain_that_holds_every_variant_passes_the_check_and_is_its_fixed_point():
    """1.4 m: ``ROBUST_GAIN_1_4_M`` passes ``check_refined``: each variant's entry into +-0.5 %, recomputed here, within
    the 10-s step less the 3-s dwell; the nominal step inside 1.5 % by 0.9 x 2 x the true-state LQR's 1.024 s; and
    the weights solved from it have it as their fixed point."""
    from hil.studies import tune
    from hil.studies.fixed_point import fixed_point_law, fixed_point_step, settling_time

    evaluator = LawEvaluator(goal_plant_config(1.4, 1))
    refined = evaluator.evaluate_full_state(3, 10**1.25, 1e-3, 0.3, robust_gain=ROBUST_GAIN_1_4_M)
    bound = tune.nominal_bound_s(1.024)
    record = tune.check_refined(evaluator, refined, bound)
    assert record["adopted"] is True and "reason" not in record
    config = controller_config_for(evaluator.nominal, **tune._shippable(refined.law))
    assert fixed_point_law(config).state_gain == pytest.approx(ROBUST_GAIN_1_4_M, rel=1e-9)
    for name, plant in zip(tune.VARIANT_NAMES, evaluator.variants[:4]):
        assert record["variant_fine_settling_s"][name] == pytest.approx(_fine_settling_s(plant, config, 10.0))
        assert _fine_settling_s(plant, config, 10.0) <= 10.0 - 3.0
    step = fixed_point_step(evaluator.nominal, config, tune.STEP_RAD, 10.0)
    inner = settling_time(step.time_s, step.tip_rad, tune.STEP_RAD, 0.015)
    assert inner == pytest.approx(record["nominal_inner_settling_s"]) and inner <= bound
