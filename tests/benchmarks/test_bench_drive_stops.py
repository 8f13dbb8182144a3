"""benchmarks/bench_drive_stops.py: the emulated drives' own stop reactions per fault, in lock-step."""

import importlib.util
from pathlib import Path

import pytest

_SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_drive_stops.py"
_SPEC = importlib.util.spec_from_file_location("bench_drive_stops", _SCRIPT)
bench = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(bench)


@pytest.mark.parametrize("fault", ["consumer heartbeat loss", "watchdog", "quick stop"])
def test_the_cia402_drives_ss1_brings_the_hub_to_standstill_and_it_stays(fault):
    row = bench._cia402(fault, 2.0)
    assert row["function"] == "SS1" and row["hub_rate_at_fault_rad_s"] > 1.0
    assert row["standstill_s"] < 1.7 and row["settled_s"] < 1.7  # the 1 s goal is not met (docs/safety.md)
    assert row["drift_rad"] < 0.01 and abs(row["travelled_rad"]) < 0.6


def test_disable_voltage_and_the_odrive_watchdog_are_a_coast():
    """STO, the documented choice: no friction, so the arm keeps its momentum over the 4 s watched."""
    for row in (bench._cia402("host disable", 2.0), bench._odrive("watchdog", 2.0)):
        assert row["function"] == "STO (coast)" and row["standstill_s"] is None
        assert row["travelled_rad"] > 0.5 * row["hub_rate_at_fault_rad_s"] * bench.FOLLOW_S


def test_the_odrives_velocity_to_zero_stops_the_hub():
    row = bench._odrive("quick stop", 2.0)
    assert row["standstill_s"] < 1.7 and row["drift_rad"] < 0.005 and abs(row["travelled_rad"]) < 0.1
