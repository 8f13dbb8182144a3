"""The flexlink pytest plugin (entry point ``pytest11`` named ``flexlink``): a HIL rig as a fixture.

A test asks for ``flexlink_rig`` and gets a ``Rig``: a bus of its own (a UDS broker started for the
test, or the SocketCAN channel ``--flexlink-channel`` names), a scenario (the built-in defaults, a
scenario file, the drive profile, a beam or settings file, the timing) and a directory under the
test's ``tmp_path`` for its run. ``rig.run()`` runs the plant and controller processes as
``flexlink hil run`` does (the run stays in the test's main thread: it owns the signal handlers that
finalise the MCAP) and returns the ``RunResult``; ``rig.run(alongside=fn)`` runs ``fn(bus, stop)`` in
a thread while the run goes on, on the rig's bus joined like any other node: the test's own frames
(an attacker, a second master) and what it reads. ``rig.bus()`` joins the bus before or after a run.
Fault injection is per test: ``rig.run(fault=[{...}])`` takes the scenario's ``[[fault]]`` tables.
The rig is configured by a marker, a keyword per scenario key::

    @pytest.mark.flexlink(drive="cia402", timing="lockstep", duration_s=3.0, beam="my_beam.toml")
    def test_my_drive(flexlink_rig):
        result = flexlink_rig.run(fault=[{"kind": "drop", "node": "plant", "start_s": 1, "end_s": 2,
                                          "fraction": 0.05}])
        assert result.passed, result.summary["failures"]

Marker keywords: ``channel`` (this test's bus, instead of ``--flexlink-channel``), ``scenario`` (a file, or the name of a shipped scenario), ``beam`` and ``settings``
(files, as ``--beam`` / ``--settings``), the ``with_overrides`` settings (``drive``, ``timing``,
``duration_s``, ``controller``, ``reference``, ``length_m``, ``node_id``, ...) and any other
top-level scenario key (``plant``, ``pass``, ``fault``, ...). Each run's MCAP and summary path are
recorded as the test's properties ``flexlink_mcap`` and ``flexlink_summary``, which ``--junitxml``
writes into the test case, so a CI report links every test to its log.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import pytest

MARKER = "flexlink"
CHANNEL_OPTION = "--flexlink-channel"
UDS = "uds"
TAP_POLL_S = 0.01
ALONGSIDE_JOIN_S = 10.0
OVERRIDE_KEYS = ("length_m", "controller", "reference", "duration_s", "timing", "period_s", "bitrate_bps", "drive",
                 "node_id")
"""Marker keywords that go through ``with_overrides`` (as the command line's flags); the others are scenario keys."""


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--flexlink-channel``: the bus of every rig (default ``uds``: a UDS broker per test)."""
    parser.getgroup("flexlink").addoption(
        CHANNEL_OPTION, default=UDS, metavar="uds|CHANNEL",
        help="bus of the flexlink_rig fixture: uds (a UDS broker of the test's own, default) or a SocketCAN "
             "channel such as vcan0 (tests sharing it must not run at once)")


def pytest_configure(config: pytest.Config) -> None:
    """Register the ``flexlink`` marker."""
    config.addinivalue_line("markers", f"{MARKER}(**scenario): configure the flexlink_rig fixture's scenario "
                                       "(drive, timing, duration_s, beam, settings, scenario, plant, fault, ...)")


@dataclass
class Rig:
    """One test's HIL rig: ``scenario_data`` (plain scenario dict, checked at ``run``) on ``channel``."""

    scenario_data: dict[str, Any]
    channel: str
    out_dir: Path
    node: pytest.Item | None = None
    runs: list[Path] = field(default_factory=list)

    def scenario(self, **changes: Any):
        """The ``Scenario`` this rig runs, with ``changes`` (scenario keys) applied on top of the marker's."""
        from hil.rig.scenario import scenario_from_dict

        return scenario_from_dict(self.scenario_data | changes)

    def bus(self, can_filters: list[dict[str, Any]] | None = None) -> can.BusABC:
        """Join the rig's bus (close it when done): send your own frames, read what the nodes send."""
        from hil.can.transport import open_bus

        return open_bus(self.channel, can_filters=can_filters)

    def run(self, alongside: Callable[[can.BusABC, threading.Event], None] | None = None, **changes: Any):
        """Run the rig's scenario (``changes``: scenario keys, e.g. ``fault=[...]``); returns the ``RunResult``.

        alongside: ``alongside(bus, stop)`` runs in a thread of its own while the run goes on, on a bus
        joined to the rig's once the run's tap listens; ``stop`` is set when the run ended (the thread is
        then joined, and what it raised is raised here).
        """
        from hil.rig.run import run_hil

        out = self.out_dir / f"run{len(self.runs)}"
        self.runs.append(out)
        helper = None if alongside is None else _Alongside(self, alongside, out / "run.mcap")
        if helper is not None:
            helper.start()
        try:
            result = run_hil(self.scenario(**changes), self.channel, out)
        finally:
            if helper is not None:
                helper.finish()
        self._record(result)
        return result

    def _record(self, result) -> None:
        summary_path = result.mcap.parent / "summary.json"
        summary_path.write_text(json.dumps(result.summary, indent=1, default=str))
        if self.node is not None:
            self.node.user_properties.append(("flexlink_mcap", str(result.mcap)))
            self.node.user_properties.append(("flexlink_summary", str(summary_path)))


class _Alongside(threading.Thread):
    """A test's own code on the rig's bus while a run goes on (``Rig.run(alongside=...)``)."""

    def __init__(self, rig: Rig, target: Callable[[can.BusABC, threading.Event], None], mcap: Path) -> None:
        super().__init__(daemon=True)
        self.rig, self.target, self.mcap = rig, target, mcap
        self.stop = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        while not self.mcap.exists() and not self.stop.wait(TAP_POLL_S):  # the tap listens once the MCAP exists
            pass
        try:
            with self.rig.bus() as bus:
                self.target(bus, self.stop)
        except BaseException as err:  # handed to the test by finish()
            self.error = err

    def finish(self) -> None:
        """Tell the target the run ended, wait for it, raise what it raised."""
        self.stop.set()
        self.join(ALONGSIDE_JOIN_S)
        if self.error is not None:
            raise self.error


def scenario_data(marker_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The plain scenario dict of a ``flexlink`` marker's keywords (see the module docstring)."""
    from flexsim.beam_file import load_beam
    from hil.core.settings_file import load_settings
    from hil.rig.scenario import builtin_scenario, read_scenario_file, with_overrides

    kwargs = dict(marker_kwargs)
    source = kwargs.pop("scenario", None)
    if source is None:
        data: dict[str, Any] = {"name": "flexlink_rig"}
    else:
        path = Path(source)
        data = read_scenario_file(path if path.suffix else builtin_scenario(str(source)))
    overrides = {key: kwargs.pop(key) for key in OVERRIDE_KEYS if key in kwargs}
    beam, settings = kwargs.pop("beam", None), kwargs.pop("settings", None)
    data = with_overrides(data | kwargs, **overrides, beam=None if beam is None else load_beam(beam),
                          settings=None if settings is None else load_settings(settings))
    return data


@pytest.fixture
def flexlink_rig(request: pytest.FixtureRequest, tmp_path: Path) -> Rig:
    """A HIL rig of this test's own (see the module docstring); its scenario is checked before it runs."""
    from contextlib import ExitStack

    from hil.can.transport import resolve_auto, resolve_bus_spec
    from hil.rig.scenario import scenario_from_dict

    marker = request.node.get_closest_marker(MARKER)
    kwargs = dict(marker.kwargs) if marker is not None else {}
    option = kwargs.pop("channel", None) or request.config.getoption(CHANNEL_OPTION)
    data = scenario_data(kwargs)
    data.setdefault("name", request.node.name)
    scenario_from_dict(data)  # a bad marker fails the test at setup, before any process starts
    with ExitStack() as stack:
        channel = f"uds:{tmp_path / 'bus.sock'}" if option == UDS else option
        resolve_auto(resolve_bus_spec(channel=channel), stack)  # a UDS broker lives as long as the test
        yield Rig(data, channel, tmp_path / "rig", request.node)
