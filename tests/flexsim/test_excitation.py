"""The experiment design: band from the guessed modes, envelope use on the guessed model, the stop."""

import numpy as np

from flexsim.excitation import ENVELOPE_USE, EnvelopeGuard, ExcitationCommander, design_excitation
from flexsim.model import build_model
from flexsim.params import BeamParams


def test_band_spans_the_guessed_first_two_modes():
    guess = BeamParams()
    f1, f2 = build_model(guess).natural_frequencies_hz
    plan = design_excitation(guess, 40.0)
    assert min(plan.frequencies_hz) < f1 < f2 < max(plan.frequencies_hz) <= 0.4 / plan.period_s
    assert np.allclose(np.array(plan.frequencies_hz) * 10.0, np.round(np.array(plan.frequencies_hz) * 10.0))


def test_schedule_stays_within_the_limit_and_the_moves_within_the_envelope():
    plan = design_excitation(BeamParams(), 40.0)
    reference, rate, excitation = plan.schedule()
    assert np.max(np.abs(reference)) <= plan.angle_limit_rad * ENVELOPE_USE
    assert np.max(np.abs(excitation)) <= plan.torque_limit_nm
    # the reference rate is the derivative of the reference (independent check by differences)
    interior = (np.abs(rate[:-1]) > 0) & (rate[:-1] == rate[1:]) & (np.r_[0.0, rate[:-2]] == rate[:-1])
    assert interior.sum() > 100
    assert np.allclose(np.diff(reference)[interior] / plan.period_s, rate[:-1][interior], rtol=1e-6)


def test_guard_latches_the_first_crossing_and_the_commander_then_sends_zero():
    guard = EnvelopeGuard(1.0, 2.0)
    assert guard.check(0, 0.5, 1.0)
    assert not guard.check(1, 1.2, 0.0)
    assert not guard.check(2, 0.0, 0.0) and guard.tripped_at == 1 and "hub angle" in guard.reason
    commander = ExcitationCommander(design_excitation(BeamParams(), 40.0))
    commander.step(0.0)
    assert commander.step(5.0) == 0.0 and commander.step(0.0) == 0.0


def test_moves_stay_within_half_the_rate_envelope():
    plan = design_excitation(BeamParams(), 40.0, rate_limit_rad_s=0.1)
    _, rate, _ = plan.schedule()
    assert 0 < np.max(np.abs(rate)) <= 0.5 * 0.1 + 1e-12
