"""The pytest plugin as a user meets it: a test file of theirs, run by pytest in a process of its own (the
plugin loaded through its ``pytest11`` entry point), its JUnit XML read back with ``junitparser``."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from junitparser import JUnitXml, Properties

from hil.rig.pytest_plugin import scenario_data
from hil.rig.scenario import scenario_from_dict

USER_TESTS = textwrap.dedent('''
    import can
    import pytest

    from hil.can.protocol import Decoder, Encoder, frame_id

    SHORT = dict(timing="lockstep", duration_s=2.0, controller="fixed", plant={"seed": 3},
                 **{"pass": {"require_converged": False}})


    @pytest.mark.flexlink(**SHORT)
    def test_nominal(flexlink_rig):
        result = flexlink_rig.run()
        assert result.passed, result.summary["failures"]


    def forge_torque(bus, stop):
        """Answer every genuine TorqueCommand with a forged one for the same sample: a second sender."""
        bus.set_filters([{"can_id": frame_id("TorqueCommand"), "can_mask": 0x7FF, "extended": False}])
        rogue, decoder = Encoder(0), Decoder(0, ("TorqueCommand",))
        while not stop.is_set():
            try:
                frame = bus.recv(0.05)
            except can.CanError:  # the run ended and its broker went away
                return
            if frame is not None and (genuine := decoder.decode(frame)) is not None:
                bus.send(rogue.encode("TorqueCommand", {"torque_q15": 32767, "controller_state": 2,
                         "sample_counter": genuine.signals["sample_counter"]}, counter=genuine.signals["counter"]))


    @pytest.mark.flexlink(**SHORT)
    def test_a_second_torque_sender_fails_the_run(flexlink_rig):
        result = flexlink_rig.run(alongside=forge_torque)
        assert not result.passed
        assert result.summary["security"]["conflicting"] >= 1


    @pytest.mark.flexlink(no_such_key=1)
    def test_a_bad_marker_errors_at_setup(flexlink_rig):
        pass
''')


@pytest.fixture(scope="module")
def user_run(tmp_path_factory) -> tuple[subprocess.CompletedProcess, JUnitXml]:
    """The user's test file run by pytest with ``--junitxml``: (process, parsed XML)."""
    folder = tmp_path_factory.mktemp("user")
    (folder / "test_user_rig.py").write_text(USER_TESTS)
    junit = folder / "junit.xml"
    process = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", str(folder),
                              f"--junitxml={junit}", "-o", "junit_family=xunit1", "--rootdir", str(folder)],
                             capture_output=True, text=True, cwd=folder, timeout=600)
    return process, JUnitXml.fromfile(str(junit))


def _cases(xml: JUnitXml) -> dict[str, object]:
    return {case.name: case for suite in xml for case in suite}


def test_a_user_test_on_the_rig_fixture_passes_and_its_case_links_its_mcap(user_run):
    process, xml = user_run
    case = _cases(xml)["test_nominal"]
    assert case.is_passed, process.stdout[-2000:]
    properties = {p.name: p.value for p in case.child(Properties)}
    mcap = Path(properties["flexlink_mcap"])
    assert mcap.is_file() and mcap.read_bytes()[:8] == b"\x89MCAP0\r\n"
    assert Path(properties["flexlink_summary"]).is_file()


def test_a_user_test_sends_its_own_frames_on_the_rigs_bus_while_it_runs(user_run):
    process, xml = user_run
    assert _cases(xml)["test_a_second_torque_sender_fails_the_run"].is_passed, process.stdout[-2000:]


def test_a_bad_marker_is_an_error_at_setup_naming_the_key(user_run):
    process, xml = user_run
    case = _cases(xml)["test_a_bad_marker_errors_at_setup"]
    assert not case.is_passed and not case.is_skipped
    assert "no_such_key" in case.result[0].message
    assert process.returncode == 1


def test_marker_keywords_map_to_scenario_keys_and_command_line_overrides():
    data = scenario_data({"drive": "cia402", "timing": "lockstep", "duration_s": 3.0, "plant": {"seed": 4}})
    scenario = scenario_from_dict(data)
    assert (scenario.drive.profile, scenario.timing, scenario.settings.duration_s) == ("cia402", "lockstep", 3.0)
    assert data["plant"]["seed"] == 4
    shipped = scenario_from_dict(scenario_data({"scenario": "frame_loss", "timing": "lockstep"}))
    assert shipped.name == "frame_loss" and len(shipped.link_faults) == 4
