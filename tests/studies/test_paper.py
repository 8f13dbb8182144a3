"""The paper's case table against its captions, and short learning runs against its claims."""

import numpy as np
import pytest

from hil.studies.fixed_point import fixed_point_gains
from hil.studies.paper import half_period_rms_rad, run_case
from hil.core.plant import Plant
from hil.studies.paper_cases import PAPER_CASES, PAPER_ENCODER_COUNTS_PER_REV, case_by_name

# Paper section 3 and the captions of Figs. 5-8: (length [m], Q, R, S, damped plant).
CAPTIONS = {
    "fig5": (0.4, 1.0, 1.0, 0.0, True),
    "fig6": (0.4, 1.0, 1.0, 0.2, False),
    "fig7": (0.8, 0.25, 1.0, 0.175, False),
    "fig8": (1.2, 0.15, 1.6, 0.25, False),
}


@pytest.mark.parametrize("name", sorted(CAPTIONS))
def test_case_table_matches_the_captions(name):
    case = case_by_name(name)
    length_m, q, r, s, damped = CAPTIONS[name]
    assert (case.length_m, case.q, case.r, case.s) == (length_m, q, r, s)
    assert (case.modal_damping > 0 or case.hub_friction_nms > 0) == damped
    assert case.figure == f"Fig. {name[-1]}"
    assert case.paper_converges


def test_suite_covers_the_undamped_s0_case_and_beams_beyond_1_2_m():
    undamped = case_by_name("fig5_undamped")
    assert (undamped.length_m, undamped.s, undamped.modal_damping, undamped.hub_friction_nms) == (0.4, 0.0, 0.0, 0.0)
    assert not undamped.paper_converges
    long = [c for c in PAPER_CASES if c.length_m > 1.2]
    assert sorted(c.length_m for c in long) == [1.4, 1.6, 2.0]
    assert not any(c.paper_converges for c in long)
    assert all(c.reference is None and c.duration_s == 100.0 for c in PAPER_CASES)
    # 10-s steps up to 1.4 m, 20-s steps beyond (the paper gives no period; a step must be long enough to settle)
    assert {c.length_m: c.sim_settings().reference for c in PAPER_CASES} == {
        0.4: "square:0.5:20", 0.8: "square:0.5:20", 1.2: "square:0.5:20", 1.4: "square:0.5:20",
        1.6: "square:0.5:40", 2.0: "square:0.5:40"}


def test_fixed_point_gains_are_q_over_r_and_kappa_s_over_r():
    case = case_by_name("fig8")
    assert fixed_point_gains(case, "s") == pytest.approx((0.15 / 1.6, 0.25 / 1.6))
    assert fixed_point_gains(case, "2s/T", 0.008)[1] == pytest.approx(250.0 * 0.25 / 1.6)


def test_fig6_case_improves_while_learning():
    # on the consistent model the network needs about 40 s to learn (docs/paper-reproduction.md)
    result = run_case(case_by_name("fig6"), duration_s=80.0)
    per_half_period = half_period_rms_rad(result.sim)
    assert len(per_half_period) == 8
    assert np.all(np.isfinite(per_half_period))
    assert np.mean(per_half_period[-2:]) < 0.6 * np.mean(per_half_period[:2])


def test_fig6_on_the_papers_own_model_settles_the_tip_but_its_torque_chatters():
    """The old last-sample verdict called this converged; the tip is settled, the Tustin-driven torque is not."""
    metrics = run_case(case_by_name("fig6"), "paper", duration_s=60.0).sim.metrics
    tail = metrics.steps[-3:]
    assert metrics.converged is False
    assert all(s.dwell_peak_to_peak_rad <= 0.01 * 0.5 * 1.5 for s in tail)  # tip within 1.5x the p-p limit
    assert any(s.reason.startswith("torque chatter") for s in tail)
    assert max(s.dwell_torque_hf_rms_nm for s in tail) > 2 * metrics.chatter_limit_nm


def test_undamped_s0_case_does_not_converge_in_the_same_budget():
    result = run_case(case_by_name("fig5_undamped"), duration_s=40.0)
    assert result.sim.metrics.converged is False
    damped = run_case(case_by_name("fig5"), duration_s=40.0)
    assert damped.sim.metrics.converged is True



def test_the_sensing_switch_changes_the_measurement_path_and_nothing_else():
    """Paper sensing: an encoder 1024 times finer, so the hub reading of the same angle differs by less than a
    paper count from the angle, while the 14-bit reading is off by up to one 14-bit count."""
    case = case_by_name("fig7")
    paper, realistic = case.sim_settings(sensing="paper"), case.sim_settings(sensing="realistic")
    assert (paper.plant.encoder_counts_per_rev, realistic.plant.encoder_counts_per_rev) == (PAPER_ENCODER_COUNTS_PER_REV,
                                                                                            16384)
    assert paper.plant.beam == realistic.plant.beam
    assert case.sim_settings(sensing="paper", learning_rate=0.1).controller_settings == case.sim_settings(
        learning_rate=0.1).controller_settings
    angles = np.linspace(0.001, 0.5, 997)
    for settings in (paper, realistic):
        encoder = Plant(settings.plant).encoder
        error = angles - np.array([encoder.read(a, 0.0) for a in angles]) * encoder.rad_per_count
        assert 0.0 <= error.min() and error.max() < encoder.rad_per_count  # floor: 0..1 count
        assert error.max() > 0.9 * encoder.rad_per_count  # and it is that coarse
    with pytest.raises(ValueError, match="sensing = 'ideal' is not allowed; choose one of paper, realistic"):
        case.sim_settings(sensing="ideal")


def test_with_the_papers_sensing_the_tustin_torque_does_not_chatter():
    """Fig. 7: realistic sensing chatters (the Tustin estimator turns 14-bit quantisation into Nyquist-rate noise);
    with the paper's ideal measurements the dwell's high-frequency torque is far below the chatter limit."""
    case = case_by_name("fig7")
    realistic = run_case(case, duration_s=60.0).sim.metrics
    paper = run_case(case, duration_s=60.0, sensing="paper").sim.metrics
    worst = max(s.dwell_torque_hf_rms_nm for s in realistic.steps[-3:])
    ideal = max(s.dwell_torque_hf_rms_nm for s in paper.steps[-3:])
    assert worst > realistic.chatter_limit_nm
    assert ideal < 0.5 * realistic.chatter_limit_nm and ideal < 0.1 * worst


@pytest.mark.parametrize("name", ["fig5", "fig5_undamped", "fig8", "long_2.0"])
def test_the_paper_column_holds_where_the_claim_holds_under_its_assumptions(name):
    """Fig. 8 fails with realistic sensing (torque chatter) and holds with the paper's ideal measurements."""
    case = case_by_name(name)
    result = run_case(case, sensing="paper")
    assert result.sim.controller_config.learning_rate == case.learning_rate_for("paper")
    assert result.sim.metrics.converged is case.paper_converges


def test_each_sensing_runs_with_its_own_tuned_learning_rate():
    case = case_by_name("fig8")
    assert (case.learning_rate_for("paper"), case.learning_rate_for("realistic")) == (0.05, 0.1)
    assert case.sim_settings(sensing="paper").controller_settings["learning_rate"] == 0.05
    assert case.sim_settings(sensing="paper", learning_rate=0.2).controller_settings["learning_rate"] == 0.2
