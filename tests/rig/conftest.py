"""Suites of the short lock-step scenarios in ``suite_scenarios/``, run once per session over UDS rigs and
shared by the suite, JUnit and HTML tests (a case costs tens of seconds of wall time on a loaded host)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.rig.rigs import uds_channels
from hil.rig.suite import SuiteResult, collect, run_suite

SUITE_SCENARIOS = Path(__file__).with_name("suite_scenarios")
"""Two short lock-step cases that pass (lockstep_a, lockstep_b) and one that must fail (impossible)."""


@pytest.fixture(scope="session")
def suite_parallel_2(tmp_path_factory) -> tuple[SuiteResult, Path]:
    """Every case of ``suite_scenarios/`` at ``--parallel 2``: (result, suite directory)."""
    out = tmp_path_factory.mktemp("suite_p2")
    cases = collect([SUITE_SCENARIOS], timing="lockstep")
    return run_suite(cases, out, uds_channels(2, out), "lockstep"), out


@pytest.fixture(scope="session")
def suite_parallel_1(tmp_path_factory) -> tuple[SuiteResult, Path]:
    """The two passing cases (``-k lockstep_``) at ``--parallel 1``: (result, suite directory)."""
    out = tmp_path_factory.mktemp("suite_p1")
    cases = collect([SUITE_SCENARIOS], "lockstep_", timing="lockstep")
    return run_suite(cases, out, uds_channels(1, out), "lockstep"), out
