"""hil.studies.adaptation: the scenarios' plant changes, the before/after figures, the learner's verdict."""

import pytest

from hil.core.metrics import StepMetrics
from hil.studies.adaptation import (
    SCENARIOS,
    Case,
    nominal_plant,
    reconverge_s,
    run_case,
    scenario_change,
    score,
    settings_of,
    verdict,
)


def _step(start_s, settled, settling_s=1.0, overshoot=2.0):
    return StepMetrics(start_s=start_s, end_s=start_s + 9.992, step_rad=0.5, rise_time_s=0.5, overshoot_pct=overshoot,
                       undershoot_pct=0.0, settling_time_s=settling_s if settled else None, steady_state_error_rad=0.0,
                       dwell_peak_to_peak_rad=0.0, dwell_torque_hf_rms_nm=0.0, complete=True, settled=settled,
                       reason="settled" if settled else "left the 2 % band")


def test_reconverge_counts_from_the_change_to_the_settling_of_the_first_step_of_the_settled_tail():
    after = [_step(40.0, True, 1.5), _step(50.0, False), _step(60.0, True, 2.0), _step(70.0, True, 0.7)]
    assert reconverge_s(after, 40.0) == pytest.approx(22.0)
    assert reconverge_s(after[:1] + after[2:], 40.0) == pytest.approx(1.5)
    assert reconverge_s(after[:2], 40.0) is None


def test_score_splits_the_steps_at_the_change():
    class Metrics:
        verdict = "converged"
        steps = tuple(_step(10.0 * k, k != 1, 0.5 + 0.1 * k, overshoot=float(k)) for k in range(8))

    figures = score(Metrics, 40.0)
    assert figures["before"] == {"steps": 3, "settled": False, "settling_s": None, "overshoot_pct": 3.0}
    assert figures["after"] == {"steps": 4, "settled": True, "settling_s": pytest.approx(1.2), "overshoot_pct": 7.0,
                                "converged": True}
    assert figures["reconverge_s"] == pytest.approx(0.9)


def _row(reconverge, settling, rms):
    return {"reconverge_s": reconverge, "after": {"settling_s": settling}, "tail_rms_rad": rms}


@pytest.mark.parametrize("learner, other, expected", [
    (_row(1.0, 1.0, 0.1), _row(None, None, 0.5), "helps"),
    (_row(None, None, 0.1), _row(2.0, 2.0, 0.1), "hurts"),
    (_row(1.0, 1.0, 0.1), _row(1.5, 1.5, 0.1), "helps"),
    (_row(1.0, 1.5, 0.1), _row(1.5, 1.0, 0.1), "hurts"),
    (_row(1.0, 1.0, 0.1), _row(1.05, 1.05, 0.105), "neutral"),
    (_row(1.0, 1.0, 0.2), _row(1.0, 1.02, 0.1), "hurts"),
])
def test_the_verdict(learner, other, expected):
    assert verdict(learner, other) == expected


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_each_scenario_changes_what_it_names(scenario):
    plant = nominal_plant(0.8, scenario)
    change = scenario_change(plant, scenario, 40.0, 80.0)
    values = dict(change.values)
    beam = plant.beam
    expected = {"payload_x0.5": {"tip_mass_kg": 0.5 * beam.tip_mass_kg}, "payload_x2": {"tip_mass_kg": 2 * beam.tip_mass_kg},
                "ei_-20pct_ramp": {"youngs_modulus_pa": 0.8 * beam.youngs_modulus_pa},
                "friction_x2": {"coulomb_friction_nm": 2 * beam.coulomb_friction_nm,
                                "static_friction_nm": 2 * beam.static_friction_nm},
                "torque_constant_-30pct": {"torque_constant_scale": 0.7}, "gauge_gain_-15pct": {"gauge_gain_scale": 0.85}}
    assert values == pytest.approx(expected[scenario])
    assert (change.at_s, change.ramp_s) == ((0.0, 80.0) if scenario == "ei_-20pct_ramp" else (40.0, 0.0))
    if scenario == "friction_x2":  # the tuned law holds 0.25 % of a rad against the nominal Coulomb friction
        assert beam.coulomb_friction_nm == pytest.approx(0.0025 * settings_of(0.8)[1]["q"])
    else:
        assert not beam.has_dry_friction
    assert plant.realistic_sensors and beam.n_modes == 4


def test_a_case_runs_with_its_change_and_scores_both_sides():
    row = run_case(Case(0.4, "payload_x2", "law", 6))
    assert row["changes_applied"] == 1 and (row["change_s"], row["duration_s"]) == (30.0, 60.0)
    assert row["before"]["settled"] and row["before"]["steps"] == 3  # the 3 steps before the change
    assert row["after"]["converged"] and row["after"]["steps"] == 3
    assert 0.0 < row["reconverge_s"] < 10.0 and row["verdict"] == "converged"
    assert 0.0 < row["peak_torque_after_nm"] <= 2.0 and 0.0 < row["tail_rms_rad"] < 0.5
    with pytest.raises(ValueError, match="weights_path is None"):
        run_case(Case(0.4, "payload_x2", "ann_frozen", 4))
