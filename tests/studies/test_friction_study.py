"""The closed-loop claim, measured: on the bench's hub friction the learned loop sticks far from the reference
without compensation (inside the dead zone of its learned law); the compensation (8-count error deadband) at the
true friction converges by the verdict, 20 % low it shrinks the offset without a limit cycle, 20 % high it hunts
(0.4 m, 0.5 % modal damping, fixed point, 100 s)."""

import pytest

from flexsim.bench import realistic_bench
from hil.core.tuning_table import tuned_entry
from hil.studies.friction_study import friction_run

LENGTH_M = 0.4


@pytest.fixture(scope="module")
def runs():
    return {scale: friction_run(LENGTH_M, scale, 100.0) for scale in (None, 0.8, 1.0, 1.2)}


@pytest.mark.slow
def test_without_compensation_the_hub_sticks_inside_the_learned_laws_dead_zone(runs):
    """At rest tip = hub, so the learned law's fixed point gives tau = Kp e (Kp = q c2b / r): the hub stays stuck
    while Kp |e| <= Ts, an offset of at most Ts / Kp."""
    settings = tuned_entry(LENGTH_M).controller_settings
    kp = settings["q"] * settings["c2b"] / settings["r"]
    ts = realistic_bench().static_friction_nm
    off = runs[None]
    assert 0.5 * ts / kp < off.offset_rad <= ts / kp
    assert not off.limit_cycle and off.hub_p2p_rad < 1e-9 and off.converged is False  # stuck: it does not move


@pytest.mark.slow
@pytest.mark.parametrize(("scale", "factor"), [(1.0, 0.1), (0.8, 0.3)])
def test_compensation_shrinks_the_offset_without_a_limit_cycle(runs, scale, factor):
    run = runs[scale]
    assert run.offset_rad < factor * runs[None].offset_rad
    assert not run.limit_cycle


@pytest.mark.slow
def test_a_model_20_percent_high_limit_cycles_with_the_8_count_deadband(runs):
    """The price of the small error deadband: 0.2 Tc of negative friction hunts (measured hub p2p 68 mrad), so the
    compensation is set at or below the identified friction (docs/controller.md)."""
    assert runs[1.2].limit_cycle and runs[1.2].offset_rad < 0.1 * runs[None].offset_rad


@pytest.mark.slow
def test_at_the_true_friction_the_compensated_loop_converges_by_the_verdict(runs):
    """Error deadband 8 encoder counts (friction_comp.compensation_for), a beam with 0.5 % modal damping: the hub
    no longer sticks outside the 2 % band (the 0.01-rad default deadband is the whole band)."""
    assert runs[1.0].converged is True
    assert runs[1.0].offset_rad < 0.02 * runs[1.0].step_rad
