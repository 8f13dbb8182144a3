"""``hil.rig.junit``: the suite's JUnit XML, read back with ``junitparser`` (what CI servers parse)."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

import pytest
from junitparser import Error, Failure, JUnitXml, Properties

from hil.rig.junit import criterion_line, write_junit
from hil.rig.suite import ERROR, INVALID, PASSED, CaseResult, SuiteCase, SuiteResult


def _suite(path: Path):
    [suite] = list(JUnitXml.fromfile(str(path)))
    return suite


def _properties(case) -> dict[str, str]:
    return {p.name: p.value for p in next(case.iterchildren(Properties))}


def test_one_case_per_scenario_the_failing_one_failed_with_its_criteria(suite_parallel_2, tmp_path):
    result, _ = suite_parallel_2
    suite = _suite(write_junit(result, tmp_path / "ci" / "junit.xml"))
    assert (suite.tests, suite.failures, suite.errors, suite.skipped) == (3, 1, 0, 0)
    assert suite.time == pytest.approx(result.time_s, abs=1e-3)
    assert {p.name: p.value for p in suite.properties()} == {"timing": "lockstep", "parallel": "2"}
    cases = {case.name: case for case in suite}
    assert list(cases) == ["impossible", "lockstep_a", "lockstep_b"]
    failing = cases["impossible"]
    [failure] = failing.result
    assert isinstance(failure, Failure) and failure.message == result.cases[0].failures[0]
    assert "overshoot [%]: FAIL: " in failure.text
    properties = _properties(failing)
    assert properties["criterion: overshoot [%]"].startswith("FAIL: ")
    assert properties["criterion: plant node exit code"] == "pass: 0 (limit 0)"
    assert properties["transport"] == "uds" and properties["mcap"].endswith("impossible/run.mcap")
    assert failing.classname == "impossible" and failing.time == pytest.approx(result.cases[0].time_s, abs=1e-3)
    for name in ("lockstep_a", "lockstep_b"):
        assert cases[name].is_passed and not cases[name].result
        assert all(v.startswith("pass: ") for k, v in _properties(cases[name]).items() if k.startswith("criterion: "))
    counted = _suite(tmp_path / "ci" / "junit.xml")
    counted.update_statistics()  # junitparser's own count of the cases agrees with the attributes
    assert (counted.tests, counted.failures, counted.errors, counted.skipped) == (3, 1, 0, 0)


def test_invalid_and_raising_cases_are_errors(tmp_path):
    criterion = {"name": "harness overruns (run valid)", "limit": 0, "measured": 2, "passed": False}
    invalid = CaseResult(SuiteCase("stalled", Path("s.toml"), {}), INVALID, 2.5, tmp_path / "s", "uds:a",
                         {"criteria": [criterion], "transport": "uds"}, ("INVALID run: 2 harness overrun(s)",))
    raised = CaseResult(SuiteCase("broken", Path("b.toml"), {}), ERROR, 0.5, tmp_path / "b", "vcan7",
                        error=("BusError", "vcan7 does not open", "Traceback ...\nBusError: vcan7 does not open"))
    passed = CaseResult(SuiteCase("fine", Path("f.toml"), {}), PASSED, 1.0, tmp_path / "f", "uds:b")
    result = SuiteResult((invalid, raised, passed), 4.0, datetime(2026, 1, 2, 3, 4, 5, tzinfo=timezone.utc),
                         "lockstep", 2)
    suite = _suite(write_junit(result, tmp_path / "junit.xml"))
    assert (suite.tests, suite.failures, suite.errors, suite.time) == (3, 0, 2, 4.0)
    assert suite.timestamp == "2026-01-02T03:04:05"
    stalled, broken, fine = list(suite)
    [error] = stalled.result
    assert isinstance(error, Error) and error.type == "invalid" and error.message.startswith("INVALID run")
    assert error.text == f"harness overruns (run valid): {criterion_line(criterion)}"
    [error] = broken.result
    assert isinstance(error, Error) and error.type == "BusError" and "Traceback" in error.text
    assert _properties(broken)["transport"] == "n/a"
    assert fine.is_passed
