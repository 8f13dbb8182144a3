"""``hil.rig.suite`` and ``hil.rig.rigs``: collection, checks, verdicts, parallel rigs without cross-talk."""

from __future__ import annotations

import threading
import time
from datetime import datetime, timezone
from pathlib import Path

import can
import pytest

from hil.can.transport import open_bus, start_broker
from hil.logs.mcap_log import read_run
from hil.rig.rigs import RigPool, rig_channels, uds_channels, vcan_channels
from hil.rig.suite import (
    ERROR,
    FAILED,
    INVALID,
    PASSED,
    CaseResult,
    SuiteCase,
    SuiteResult,
    case_directory,
    check_parallel,
    collect,
    run_suite,
)

SUITE_SCENARIOS = Path(__file__).with_name("suite_scenarios")
SCENARIO = """name = "{name}"
duration_s = 2.0
timing = "lockstep"
[pass]
require_converged = false
"""
SAMPLE_TOPICS = ("/plant/truth", "/can/SensorFrame", "/can/TorqueCommand", "/can/PlantTruthAngles",
                 "/can/PlantTruthModal", "/can/ModeCommand", "/can/ParamAck", "/can/Setpoint")
"""Topics paced by the plant's samples: identical, message for message, in every lock-step run of a case."""
WALL_CLOCK_TOPICS = {"/can/HeartbeatController", "/can/HeartbeatPlant", "/can/SecOcAuth", "/can/TelemetryCost",
                     "/can/TelemetryStatus", "/can/TelemetryTiming", "/can/frames", "/timing"}
"""Topics whose content follows the wall clock or the run's own key (see the test's docstring)."""
WALL_CLOCK = {"timestamp_s"}
"""Fields of the wall clock (tap receive time)."""
VM_DURATION_S = 20.0
"""The vcan cases run longer in the VM: a lock-step run's wall budget is 30 s + 10 x its duration, and the VM's
one CPU starts four node processes at once over hostfs (on a loaded host 50 to over 110 s before the first frame)."""
VM_ALLOWED_FAILURES = frozenset({"the run did not finish in time"})
"""On a loaded host the VM's one CPU takes about 60 ms per lock-step sample of two cases at once: the runs
outlast their wall budget. Every other criterion must hold; the bus separation does not depend on the budget."""
FOREIGN_ID = 0x7E0
"""An id no node and no decoder knows: the tap counts it foreign and no criterion judges it."""


def _write(folder: Path, name: str, extra: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    path.write_text(SCENARIO.format(name=name) + extra)
    return path


# -- collection ----------------------------------------------------------------------------------
def test_a_folder_is_every_toml_in_it_sorted_and_a_suite_table_makes_one_case_per_combination(tmp_path):
    _write(tmp_path, "b")
    _write(tmp_path, "a", "[suite]\nlength_m = [0.4, 0.8]\nseed = [1, 2]\n")
    (tmp_path / "notes.txt").write_text("not a scenario")
    cases = collect([tmp_path])
    assert [c.name for c in cases] == ["a[length_m=0.4,seed=1]", "a[length_m=0.4,seed=2]",
                                       "a[length_m=0.8,seed=1]", "a[length_m=0.8,seed=2]", "b"]
    third = cases[2].data
    assert third["beam"]["length_m"] == 0.8 and third["plant"]["seed"] == 1 and "suite" not in third
    assert cases[2].directory_name == "a_length_m=0.8_seed=1"


def test_overrides_apply_to_every_case_and_k_selects_by_substring(tmp_path):
    _write(tmp_path, "alpha")
    _write(tmp_path, "Beta")
    cases = collect([tmp_path], "BET", timing="realtime", duration_s=1.0)
    assert [c.name for c in cases] == ["Beta"]
    assert cases[0].data["timing"] == "realtime" and cases[0].data["duration_s"] == 1.0


@pytest.mark.parametrize("extra, message", [
    ("[suite]\nlength_m = [0.4, 20.0]\n", "suite.length_m[1] = 20.0 is out of range"),
    ("[suite]\nseed = [-1]\n", "suite.seed[0] = -1 is out of range; allowed an integer 0 <= seed < 2**32"),
    ("[suite]\nseed = [3, 3]\n", "suite.seed = [3, 3] lists a value twice"),
    ("[suite]\nseed = []\n", "suite.seed = [] is not allowed; it must be a non-empty list"),
    ("[suite]\nlengths = [0.4]\n", "suite: unknown key(s) lengths; allowed: length_m, seed"),
    ("[suite]\nlength_m = ['long']\n", "suite.length_m[0] = 'long' has the wrong type"),
])
def test_a_bad_suite_table_names_the_file_and_the_field(tmp_path, extra, message):
    path = _write(tmp_path, "bad", extra)
    with pytest.raises(ValueError, match="^" + str(path)) as error:
        collect([path])
    assert message in str(error.value)


def test_bad_paths_names_and_keywords_are_value_errors(tmp_path):
    with pytest.raises(ValueError, match="no such scenario file or folder"):
        collect([tmp_path / "missing"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="holds no \\*.toml"):
        collect([tmp_path / "empty"])
    _write(tmp_path / "one", "twin")
    _write(tmp_path / "two", "twin")
    with pytest.raises(ValueError, match="the name is taken by twin"):
        collect([tmp_path / "one", tmp_path / "two"])
    with pytest.raises(ValueError, match="-k 'zzz': no case name contains it"):
        collect([tmp_path / "one"], "zzz")
    case = _write(tmp_path / "three", "late", '[[parameters]]\nname = "q"\nvalue = 1.0\nat_s = 10.0\n')
    with pytest.raises(ValueError, match="case late: .*at_s = 10.0 is out of range"):
        collect([case])


def test_case_directory_is_file_name_safe():
    assert case_directory("x[length_m=0.4,seed=1]") == "x_length_m=0.4_seed=1"
    assert case_directory("a b/c") == "a_b_c"


def test_real_time_cases_are_not_run_in_parallel_unless_asked():
    check_parallel(1, "realtime", False)
    check_parallel(2, "lockstep", False)
    check_parallel(2, "realtime", True)
    with pytest.raises(ValueError, match="--parallel 2: real-time cases would share the CPU"):
        check_parallel(2, "realtime", False)
    with pytest.raises(ValueError, match="--parallel 0: allowed an integer >= 1"):
        check_parallel(0, "lockstep", False)


# -- rigs ----------------------------------------------------------------------------------------
def test_each_rig_gets_a_bus_of_its_own(tmp_path):
    assert uds_channels(2, tmp_path) == [f"uds:{tmp_path}/rig0.sock", f"uds:{tmp_path}/rig1.sock"]
    assert rig_channels("uds", 2, tmp_path) == uds_channels(2, tmp_path)
    assert rig_channels("auto", 2, tmp_path) in (["vcan0", "vcan1"], uds_channels(2, tmp_path))
    assert rig_channels("vcan0,vcan1,vcan2", 2, tmp_path) == ["vcan0", "vcan1", "vcan2"]
    with pytest.raises(ValueError, match="1 channel\\(s\\) for --parallel 2"):
        rig_channels("vcan0", 2, tmp_path)
    with pytest.raises(ValueError, match="list distinct channels"):
        rig_channels("vcan0,vcan0", 2, tmp_path)
    pool = RigPool(["a", "b"])
    assert (pool.take(), pool.take(), pool.free) == ("a", "b", 0)
    pool.give_back("b")
    assert pool.take() == "b"


# -- verdicts ------------------------------------------------------------------------------------
def _result(*statuses: str) -> SuiteResult:
    case = SuiteCase("c", Path("c.toml"), {})
    return SuiteResult(tuple(CaseResult(case, s, 1.0, Path("c"), "uds:x") for s in statuses), 1.0,
                       datetime.now(timezone.utc), "lockstep", 1)


def test_exit_code_every_case_passed_0_a_failure_or_error_1_else_invalid_3():
    assert _result(PASSED, PASSED).exit_code == 0
    assert _result(PASSED, FAILED, INVALID).exit_code == 1
    assert _result(ERROR).exit_code == 1
    assert _result(PASSED, INVALID).exit_code == 3


def test_a_suite_reports_the_failing_case_failed_and_the_others_passed(suite_parallel_2):
    result, out = suite_parallel_2
    by_name = {c.case.name: c for c in result.cases}
    assert [c.case.name for c in result.cases] == ["impossible", "lockstep_a", "lockstep_b"]
    for name in ("lockstep_a", "lockstep_b"):
        assert by_name[name].status == PASSED, by_name[name].failures
    failing = by_name["impossible"]
    assert failing.status == FAILED and len(failing.failures) == 1
    assert failing.failures[0].startswith("overshoot ") and failing.failures[0].endswith("> -1.0 %")
    assert result.exit_code == 1
    for case in result.cases:
        assert case.mcap == out / case.case.directory_name / "run.mcap" and case.mcap.is_file()
        assert {"report", "loop", "timing"} <= set(case.files)
    assert len({c.channel for c in result.cases}) == 2  # two rigs, one bus each


def _decoded(mcap: Path) -> dict[str, list[dict]]:
    """Every message of the sample-paced topics without its wall-clock fields."""
    run = read_run(mcap)
    return {topic: [{k: v for k, v in m.data.items() if k not in WALL_CLOCK} for m in run.messages[topic]]
            for topic in run.messages}


def test_parallel_2_gives_the_verdicts_and_messages_of_parallel_1(suite_parallel_1, suite_parallel_2):
    """The same lock-step cases on two rigs at once and one after the other: the same criteria outcomes
    and, topic by topic, the same decoded messages on every sample-paced topic (the closed loop bit for
    bit). What differs is of the wall clock or of the run's key: tap timestamps; heartbeats (every
    100 ms of wall time: count, uptime, state); ``/timing`` (round trip); SecOcAuth MACs (each run's
    ephemeral key); the raw ``/can/frames`` (all of these); and TelemetryCost/Status/Timing — the
    controller node sends a step's telemetry deferred, reading the controller's cost, weight checksum
    and saturation count when it sends, so when the next sample has been stepped by then they are
    that sample's (and step time is wall time)."""
    one = {c.case.name: c for c in suite_parallel_1[0].cases}
    two = {c.case.name: c for c in suite_parallel_2[0].cases}
    for name in ("lockstep_a", "lockstep_b"):
        assert one[name].status == two[name].status == PASSED, (one[name].failures, two[name].failures)
        assert [(c["name"], c["passed"]) for c in one[name].criteria] == \
               [(c["name"], c["passed"]) for c in two[name].criteria]
        first, second = _decoded(one[name].mcap), _decoded(two[name].mcap)
        assert set(first) == set(second)
        assert {topic for topic in first if first[topic] != second[topic]} <= WALL_CLOCK_TOPICS
        for topic in SAMPLE_TOPICS:
            assert first[topic] == second[topic], (name, topic)
        assert len(first["/plant/truth"]) == len(first["/can/TelemetryCost"]) == 250


def _flood(channel: str, done: threading.Event) -> None:
    """Send a foreign frame on ``channel`` every 50 ms until ``done``."""
    bus = open_bus(channel)
    try:
        while not done.is_set():
            bus.send(can.Message(arbitration_id=FOREIGN_ID, data=bytes(8), is_extended_id=False))
            time.sleep(0.05)
    finally:
        bus.shutdown()


def _cross_talk(channels: list[str], out: Path, duration_s: float | None = None,
                allowed_failures: frozenset[str] = frozenset()) -> None:
    """Run the two passing cases at once on ``channels`` while frames are sent on the first rig's bus only:
    the first case's tap sees them, the second's sees none, and both pass (but for ``allowed_failures``)."""
    cases = collect([SUITE_SCENARIOS], "lockstep_", timing="lockstep", duration_s=duration_s)
    done = threading.Event()
    sender = threading.Thread(target=_flood, args=(channels[0], done))
    sender.start()
    try:
        result = run_suite(cases, out, channels, "lockstep")
    finally:
        done.set()
        sender.join()
    on_first, on_second = result.cases
    assert (on_first.channel, on_second.channel) == tuple(channels)
    for case in result.cases:
        assert case.summary is not None and case.summary["duration_s"] > 0, case.error
        assert set(case.failures) <= allowed_failures, case.failures
    assert on_first.summary["foreign_frames"] > 0
    assert on_second.summary["foreign_frames"] == 0
    frames = read_run(on_second.mcap).messages["/can/frames"]
    assert frames and all(m.data["id"] != FOREIGN_ID for m in frames)


def test_parallel_cases_on_uds_rigs_do_not_hear_each_other(tmp_path):
    channels = uds_channels(2, tmp_path)
    with start_broker(channels[0][len("uds:"):]):  # the first rig's bus is up before its case, for the sender
        _cross_talk(channels, tmp_path / "suite")


@pytest.mark.vcan
def test_parallel_cases_on_vcan0_and_vcan1_do_not_hear_each_other(tmp_path):
    channels = vcan_channels(2)
    if not channels:
        pytest.skip('no vcan1 here: run in the VM with VCAN_VM_IFACES="vcan0 vcan1"')
    _cross_talk(channels, tmp_path / "suite", VM_DURATION_S, VM_ALLOWED_FAILURES)
