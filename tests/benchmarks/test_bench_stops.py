"""benchmarks/bench_stops.py: the forged-torque attack from full speed, with the plant's stop and with
protocol version 3's coast, in lock-step."""

import importlib.util
from pathlib import Path

import pytest

_SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_stops.py"
_SPEC = importlib.util.spec_from_file_location("bench_stops", _SCRIPT)
bench = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(bench)


@pytest.fixture(scope="module")
def full_speed():
    at_s, rate_rad_s = bench.full_speed()
    assert 0.0 < at_s < 1.0 and abs(rate_rad_s) > 1.0  # the default step at 2 N*m: the hub turns at 2 rad/s
    return at_s, rate_rad_s


def test_the_forged_torque_attack_ends_with_the_hub_settled_and_held(full_speed):
    record = bench.lockstep_case("forged_torque", *full_speed)
    assert (record["cause"], record["function"]) == ("conflict", "SS2")
    assert record["hub_rate_at_fault_rad_s"] == pytest.approx(full_speed[1], abs=0.1)
    assert record["settled_s"] < 1.6 and record["drift_rad"] < 0.003 and record["held_s"] > 2.0
    assert abs(record["travel_rad"]) < 0.3


def test_with_version_3s_reaction_the_same_attack_is_a_coast(full_speed):
    record = bench.lockstep_case("coast_before", *full_speed)
    assert record["function"] == "STO" and record["settled_s"] is None
    # no friction: the arm keeps its momentum, about the full speed times the 4 s watched
    assert abs(record["travel_rad"]) > 0.5 * abs(full_speed[1]) * bench.AFTER_S


def test_an_unknown_case_is_refused():
    with pytest.raises(ValueError, match="case = 'typo' is not allowed"):
        bench.lockstep_case("typo", 0.1, 1.0)
