"""HIL pass criteria: every criterion listed with limit and measurement; converged by default; deadline allowance."""

import numpy as np
import pytest

from hil.core.metrics import VerdictBasis, run_metrics
from hil.rig.criteria import DEADLINE_MISSES_PER_MINUTE, deadline_allowance, evaluate
from hil.rig.run import run_hil
from hil.rig.scenario import scenario_from_dict, with_overrides

PERIOD_S = 0.008
BASIS = VerdictBasis(2.2, 2.0)


def _metrics(oscillation_rad: float) -> dict:
    """Metrics of a 40-s square-wave run (4 steps): a clean first-order response plus a 1.7 Hz oscillation."""
    t = np.arange(0.0, 40.0, PERIOD_S)
    ref = np.where((t // 10.0) % 2 == 0, 0.5, 0.0)
    since = t % 10.0
    before = np.where(ref > 0, 0.0, 0.5)
    y = before + (ref - before) * (1 - np.exp(-since / 0.3)) + oscillation_rad * np.sin(2 * np.pi * 1.7 * t)
    return run_metrics(t, y, ref, np.zeros_like(t), BASIS).as_dict()


def _harness(plant_overruns: int = 0, harness_trips: int = 0) -> dict:
    return {"overruns": plant_overruns, "plant_overruns": plant_overruns, "controller_overruns": 0,
            "watchdog_trips": harness_trips, "worst_lateness_s": 0.07 if plant_overruns else 0.001,
            "worst_controller_gap_s": 0.002, "horizon_s": 0.05}


SECURITY_CLEAN = {"unauthenticated": 0, "conflicting": 0, "refused": 0, "torque_outside_run": 0,
                  "unexpected_parameter_changes": 0}


def _evaluate(passes: dict, metrics: dict, timing: str = "realtime", misses: int = 0, unanswered: int = 0,
              duration_s: float = 40.0, harness: dict | None = None, watchdog_trips: int = 0,
              security: dict | None = None, mode_failures: tuple[str, ...] = (), link_faults: list | None = None):
    data = {"duration_s": duration_s, "timing": timing, "pass": passes}
    if link_faults:
        data["fault"] = link_faults
    scenario = scenario_from_dict(with_overrides(data))
    harness = _harness() if harness is None else harness
    summary = {"exit_codes": {"plant": 0, "controller": 0}, "controller_state": "RUN", "metrics": metrics,
               "security": SECURITY_CLEAN | (security or {}),
               "mode_commands": {"sent": 2, "retries": 0, "failures": list(mode_failures)},
               "parameters": {"commands": [], "accepted": 0, "not_sent": 0}, "deadline_misses": misses,
               "faults_detected": {"plant_watchdog_trips": watchdog_trips, "controller_sensor_timeouts": 0},
               "harness": harness, "invalid": harness["overruns"] > 0, "unanswered_samples": unanswered}
    return evaluate(scenario, summary, {"steps": round(duration_s / PERIOD_S)}, {}, {"timed_out": False})


def _by_name(criteria):
    return {c["name"]: c for c in criteria}


def test_every_criterion_is_listed_with_limit_measurement_and_verdict():
    criteria, failures = _evaluate({}, _metrics(0.0))
    assert failures == []
    names = [c["name"] for c in criteria]
    assert names == ["harness overruns (run valid)", "plant node exit code", "controller node exit code",
                     "finished in time", "not interrupted", "parameter commands accepted", "mode commands answered",
                     "bus attacks", "fault", "converged", "deadline misses"]
    assert all(set(c) == {"name", "limit", "measured", "passed"} and c["passed"] for c in criteria)
    converged = _by_name(criteria)["converged"]
    assert converged["limit"] == "last 3 steps settled"
    assert converged["measured"].startswith("verdict over steps 2..4 of 4, t = 10..39.992 s")


def test_an_oscillating_tip_fails_by_default_and_opting_out_is_visible():
    oscillating = _metrics(0.1)
    criteria, failures = _evaluate({}, oscillating)
    assert not _by_name(criteria)["converged"]["passed"]
    assert failures == [f"the run did not converge ({oscillating['horizon']})"]
    criteria, failures = _evaluate({"require_converged": False}, oscillating)
    assert failures == []
    assert _by_name(criteria)["converged"] == {"name": "converged", "limit": "not required",
                                               "measured": oscillating["horizon"], "passed": True}


def test_a_run_too_short_for_the_verdict_is_not_a_pass():
    t = np.arange(0.0, 10.0, PERIOD_S)
    short = run_metrics(t, 0.5 * (1 - np.exp(-t / 0.3)), np.full_like(t, 0.5), np.zeros_like(t), BASIS).as_dict()
    _, failures = _evaluate({}, short, duration_s=10.0)
    assert len(failures) == 1 and "too short" in failures[0]


@pytest.mark.parametrize("duration_s, allowed", [(10.0, 1), (60.0, 1), (61.0, 2), (600.0, 10)])
def test_realtime_deadline_allowance_is_one_per_started_minute(duration_s, allowed):
    assert allowed == DEADLINE_MISSES_PER_MINUTE * int(np.ceil(duration_s / 60.0))
    metrics = _metrics(0.0)
    scenario = scenario_from_dict(with_overrides({"duration_s": duration_s}))
    assert deadline_allowance(scenario) == allowed
    assert _evaluate({}, metrics, misses=allowed, duration_s=duration_s)[1] == []
    criteria, failures = _evaluate({}, metrics, misses=allowed + 1, duration_s=duration_s)
    assert failures == [f"{allowed + 1} deadline misses > {allowed}"]
    assert _by_name(criteria)["deadline misses"]["limit"] == f"<= {allowed} (default)"


def test_lockstep_allows_no_unanswered_sample_unless_the_scenario_says_so():
    metrics = _metrics(0.0)
    criteria, failures = _evaluate({}, metrics, timing="lockstep", misses=None, unanswered=1)
    assert failures == ["1 unanswered samples (lock-step) > 0"]
    assert _by_name(criteria)["unanswered samples (lock-step)"]["measured"] == 1
    assert _evaluate({"max_deadline_misses": 3}, metrics, timing="lockstep", misses=None, unanswered=3)[1] == []


@pytest.mark.parametrize("values, message", [({"require_converged": "yes"}, "require_converged"),
                                             ({"max_deadline_misses": -1}, "max_deadline_misses = -1")])
def test_bad_pass_values_are_rejected(values, message):
    with pytest.raises(ValueError, match=message):
        scenario_from_dict(with_overrides({"pass": values}))


def test_a_lockstep_run_that_does_not_converge_fails_and_says_why(tmp_path):
    """Fig. 6's settings on the undamped 0.4 m beam (paper cost, Tustin, Q = R = 1, S = 0.2; its fixed-point law
    is unstable, docs/paper-reproduction.md) over 3 steps of 10 s: the tip swings, FAILED."""
    swing = {"velocity_estimator": "tustin", "cost": "paper", "q": 1.0, "r": 1.0, "s": 0.2}
    scenario = scenario_from_dict(with_overrides({"name": "swing", "controller": "fixed", "duration_s": 30.0,
                                                  "timing": "lockstep", "controller_settings": swing}))
    result = run_hil(scenario, f"uds:{tmp_path / 'bus.sock'}", tmp_path / "run")
    summary = result.summary
    assert not result.passed
    failing = [c["name"] for c in summary["criteria"] if not c["passed"]]
    # on a heavily loaded machine a sample may also go unanswered for the 0.5 s lock-step timeout (and a held
    # torque may then trip a fault); the verdict must fail either way
    assert "converged" in failing
    assert summary["metrics"]["verdict"] == "not converged" and summary["metrics"]["verdict_steps"] == [1, 3]
    assert max(s["dwell_peak_to_peak_rad"] for s in summary["metrics"]["steps"]) > 0.005  # 1 % of the 0.5 rad step


def test_a_harness_overrun_makes_the_run_invalid_and_its_trip_is_not_the_controllers():
    criteria, failures = _evaluate({}, _metrics(0.0), harness=_harness(1, 1), watchdog_trips=1)
    assert failures[0].startswith("INVALID run: 1 harness overrun(s)") and "70.0 ms" in failures[0]
    assert _by_name(criteria)["fault"]["passed"]  # the one trip was the harness's
    _, failures = _evaluate({}, _metrics(0.0), watchdog_trips=1)  # on time, a trip: the controller's
    assert len(failures) == 1 and failures[0].startswith("unexpected FAULT")


@pytest.mark.parametrize("seen", [{"unauthenticated": 2}, {"conflicting": 1}, {"torque_outside_run": 5},
                                  {"unexpected_parameter_changes": 1}, {"refused": 3}])
def test_any_sign_of_a_second_sender_fails_the_run(seen):
    """On main a torque spoof that spun the beam printed PASSED: no criterion read what the nodes counted."""
    criteria, failures = _evaluate({}, _metrics(0.0), security=seen)
    attacks = _by_name(criteria)["bus attacks"]
    assert not attacks["passed"] and failures == [f"bus attack seen: {next(iter(seen.values()))} "
                                                  f"{next(iter(seen)).replace('_', ' ')}"]


def test_refused_frames_are_not_judged_when_the_scenario_injects_link_faults():
    faults = [{"node": "plant", "kind": "corrupt", "start_s": 2.0, "end_s": 4.0, "fraction": 0.1}]
    criteria, failures = _evaluate({}, _metrics(0.0), security={"refused": 40}, link_faults=faults)
    assert failures == [] and "not judged" in _by_name(criteria)["bus attacks"]["limit"]


def test_a_mode_command_the_controller_did_not_follow_fails_the_run():
    criteria, failures = _evaluate({}, _metrics(0.0), mode_failures=("ModeCommand disable unanswered after 4 tries",))
    assert not _by_name(criteria)["mode commands answered"]["passed"]
    assert failures == ["ModeCommand disable unanswered after 4 tries"]
