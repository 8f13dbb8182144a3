"""The recorded sensor stream of a run: what its controller was given, call by call, from the MCAP alone.

``sensor_stream(path)`` replays a HIL or deploy MCAP (``hil.logs.replay.replay_run``: the recorded
controller kind and configuration, the run's drive profile) and records every call the node made
on its controller, in order: ``step(Measurement)`` (hub encoder counts, strain ADC codes, setpoint
counts of each sample it stepped on) and the host's and the node's commands (``enable``,
``disable``, ``set_learning``, ``reset``, ``reset_weights``, ``set_parameter``,
``on_sensor_timeout``). The replay's verdict comes with it: when it matched, the stream is
exactly what the recorded controller saw. Other controllers then run on the same stream
(``hil.studies.accuracy_capture``: fixed vs float on a real capture).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_model.config import ControllerConfig
from firmware_model.interface import Command, Controller, Measurement
from firmware_model.weights import Weights, initial_weights
from hil.logs.mcap_log import read_run
from hil.logs.replay import ReplayResult, recorded_weights, replay_run
from hil.nodes.controller_node import ControllerNode

RECORDED_CALLS = ("enable", "disable", "set_learning", "reset", "reset_weights", "set_parameter", "on_sensor_timeout")
"""The controller calls besides ``step`` a node makes (the ``firmware_model.interface.Controller`` commands)."""
Call = tuple[str, tuple[Any, ...]]
"""One call: the method's name and its arguments (``("step", (Measurement,))``)."""


class RecordingController:
    """A controller that records every call of ``RECORDED_CALLS`` and ``step`` and hands it on to ``inner``."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.calls: list[Call] = []
        self.config = inner.config

    def step(self, measurement: Measurement) -> Command:
        """Record and step."""
        self.calls.append(("step", (measurement,)))
        return self.inner.step(measurement)

    def __getattr__(self, name: str) -> Any:
        """Every other attribute is ``inner``'s; the commands are recorded on the way."""
        attribute = getattr(self.inner, name)
        if name not in RECORDED_CALLS:
            return attribute

        def recorded(*args: Any) -> Any:
            self.calls.append((name, args))
            return attribute(*args)
        return recorded


@dataclass(frozen=True)
class SensorStream:
    """A run's controller calls, its configuration and initial weights, and the replay that produced them."""

    source: str
    kind: str
    controller: str
    config: ControllerConfig
    weights: Weights
    calls: tuple[Call, ...]
    replay: ReplayResult

    @property
    def steps(self) -> int:
        """The samples the controller stepped on."""
        return sum(1 for name, _ in self.calls if name == "step")


def sensor_stream(path: str | Path) -> SensorStream:
    """The sensor stream of the HIL or deploy MCAP ``path`` (module docstring); ``ValueError`` as ``replay_run``."""
    recorders: list[RecordingController] = []

    def record(node: ControllerNode) -> None:
        recorder = RecordingController(node.controller)
        node.controller = recorder
        recorders.append(recorder)

    result = replay_run(path, on_node=record)
    run = read_run(path)
    config = recorders[0].config
    run_config = run.metadata.get("run_config") or {}
    weights = recorded_weights(run)
    return SensorStream(source=str(path), kind=_kind(run_config), controller=result.controller, config=config,
                        weights=initial_weights(config) if weights is None else weights,
                        calls=tuple(recorders[0].calls), replay=result)


def _kind(run_config: dict[str, str]) -> str:
    return "deploy" if run_config.get("kind") == "deploy" else "hil"

