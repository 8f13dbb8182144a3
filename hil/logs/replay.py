"""Replay a HIL run's recorded frames into a fresh controller node and compare its torque commands.

``replay_run(path, controller=None, settings={})`` (a run's MCAP; ``replay_capture`` does the same
for a CAN capture in candump/ASC/BLF/TRC form with the configuration given from outside):

1. builds the controller from the MCAP's ``run_config`` record — the recorded controller kind
   (or ``controller``) and the full recorded ``ControllerConfig`` with ``settings`` replacing
   fields (e.g. ``{"learning_rate": 0.1}``); initial weights come from ``weight_seed`` as in
   the run — inside a ``ControllerNode`` built as ``flexlink controller`` builds it;
2. feeds it every frame of ``/can/frames`` in recorded order (log time = the bus timestamp),
   ``now_s`` = the frame's timestamp, polling the node at each frame's time so a sensor
   timeout fires as on the MCU; the node's decoder takes what the controller consumes
   (SensorFrame, SensorStrain, Setpoint, and the host's ModeCommand — enable, disable,
   reset_weights — and ParamCommand, which the orchestrator's tap records at their place in
   the bus order) and ignores the rest;
3. pairs its TorqueCommand frames with the recorded ones by the sample they answer (the
   unwrapped ``sample_counter``) and compares the 8 bytes bit for bit (state, torque, sample
   counter, fault, flags, E2E counter and CRC);
4. pairs its ParamAck frames (answers to ParamCommand and reset_weights) with the recorded
   ones by their place in the controller's ParamAck sequence (unwrapped from the E2E rolling
   counter, so an answer lost on the link does not shift the rest) and compares them the same way.

A deploy run's MCAP (``flexlink deploy run``, ``run_config`` kind ``deploy``) replays the same way through a
node of its drive profile (``drive_link_of``; the initial weights from the ``weights.npz`` attachment when the
run had a weights file), with three differences that make it exact (``replayed_frames``, ``feed_deploy``):
frames in file order (the one process's handling order), host messages received from the bus left out (the
deploy process is the host), and the node polled at the moments the recorded node was (its own frames'
timestamps) rather than at each frame's, so a cia402 master's SYNC schedule is the recorded one; its torque
commands pair by their place in the sequence (a CiA 402 sample counter wraps at 240).

Recorded torque and ack frames that fail the E2E check (corrupted on the link) are not
compared; a replayed answer with no recorded one (dropped on the link, or past the end of a
truncated file) is counted, not a mismatch; a recorded answer the replay did not give is a
mismatch. A file cut (truncated) before its ``run_config`` record or its first TorqueCommand cannot
be replayed: the ``ValueError`` says where it ends. Limits: the replay cannot know frames the real
node dropped as stale (real-time runs judge age on the node's own clock), nor initial weights
loaded from a file, nor which frames of an outside sender went by before the controller joined
the bus (all are fed).
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from firmware_model.c_params import config_from_dict
from firmware_model.config import ControllerConfig
from firmware_model.weights import Weights
from flexsim.faults import Fault
from flexsim.params import BeamParams
from flexsim.plant_change import PlantChange
from hil.can.e2e import COUNTER_MODULUS
from hil.can.protocol import Decoder, SampleUnwrapper, frame_id, message
from hil.can.secoc import Key
from hil.core.controllers import build_controller
from hil.core.plant import Plant, PlantConfig
from hil.logs.capture import read_capture
from hil.logs.deploy_config import DEPLOY_KIND, WEIGHTS_ATTACHMENT
from hil.logs.mcap_log import (
    CAN_FRAMES_TOPIC,
    RunData,
    RunScan,
    cut_note,
    frame_of,
    logged_frames,
    read_run,
    starts_as_mcap,
)
from hil.logs.report import metadata_values
from hil.nodes.controller_node import HOST_MESSAGES, LOCKSTEP_SENSOR_TIMEOUT_S, ControllerNode
from hil.nodes.drives.base import DriveLink
from hil.nodes.drives.profile import DriveSettings, controller_link

FAULT_FIELDS = ("encoder_faults", "strain_faults", "actuator_faults")
TORQUE, ACK = "TorqueCommand", "ParamAck"


@dataclass(frozen=True)
class TorqueMismatch:
    """The first sample whose replayed TorqueCommand differs from the recorded one (``sample``: the unwrapped sample
    counter; a deploy run's: the command's place in the sequence, 0 = the first, as its drive's trigger counter
    wraps sooner, e.g. a CiA 402 SYNC counter at 240)."""

    sample: int
    recorded_hex: str | None
    replayed_hex: str | None
    recorded_signals: dict[str, int] | None
    replayed_signals: dict[str, int] | None


@dataclass(frozen=True)
class AckMismatch:
    """The first ParamAck whose replayed frame differs from the recorded one (``index``: 0 = the first ack)."""

    index: int
    recorded_hex: str | None
    replayed_hex: str | None
    recorded_signals: dict[str, int] | None
    replayed_signals: dict[str, int] | None


@dataclass(frozen=True)
class ReplayResult:
    """Outcome of a replay: counts of the comparison and the first mismatch."""

    mcap: str
    complete_file: bool
    controller: str
    settings: dict[str, Any]
    recorded: int
    replayed: int
    compared: int
    mismatches: int
    corrupted_recorded: int
    not_recorded: int
    first_mismatch: TorqueMismatch | None
    acks_recorded: int
    acks_replayed: int
    acks_compared: int
    ack_mismatches: int
    acks_not_recorded: int
    first_ack_mismatch: AckMismatch | None

    @property
    def matched(self) -> bool:
        """Every recorded, intact torque command (there was one) and ParamAck was reproduced bit for bit."""
        return self.compared > 0 and self.mismatches == 0 and self.ack_mismatches == 0

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict, ``matched`` included."""
        return dataclasses.asdict(self) | {"matched": self.matched}


def replay_run(path: str | Path, controller: str | None = None, settings: Mapping[str, Any] | None = None,
               key: Key | None = None, on_node: Callable[[ControllerNode], None] | None = None) -> ReplayResult:
    """Replay the run in ``path`` (see the module docstring); ``ValueError`` if it is not a HIL run, or is
    cut before its ``run_config`` record or its first TorqueCommand.

    key: the run's SecOC key when it still exists (``--key-file``); without it the node checks the
    recorded authenticators' freshness but trusts their MACs (the MCAP never holds the key).
    on_node: called with the fresh node before any frame (``hil.logs.sensor_stream`` records its controller's calls).
    """
    run = read_run(path)
    run_config = metadata_values(run, "run_config")
    if not run_config or "controller_config" not in run_config:
        raise ValueError(unconfigured(path, run))
    frames, outputs = replayed_frames(path, run, run_config)
    wanted = frame_id(TORQUE, int(run_config.get("node_id", 0)))
    if not run.complete and not any(frame.arbitration_id == wanted for frame in frames):
        raise ValueError(f"{cut_note(path)} before its first TorqueCommand: nothing to compare")
    return replay_frames(frames, run_config, str(path), run.complete, controller, settings, key, recorded_weights(run),
                         outputs, on_node)


def replayed_frames(path: str | Path, run: RunData, run_config: Mapping[str, Any]) -> tuple[list[can.Message],
                                                                                          list[bool] | None]:
    """The recorded frames a replay feeds, and (deploy runs) which of them the node itself sent.

    A HIL run: every frame, in log-time (bus) order; None. A deploy run: in file order (the order its one
    process handled them: a host Setpoint applied before a frame received earlier but taken from the queue
    after it), without the host messages received from the bus (the deploy process is the host and sent every
    authentic one itself, so a received one carries another key, such as the emulated drive's own Setpoint
    frames, and the real node refused it; the replay trusts MACs and cannot tell them apart), and a flag per
    frame: True for a frame of the node's own (what ``feed_deploy`` polls at).
    """
    if run_config.get("kind") != DEPLOY_KIND:
        return [frame for frame, _direction in logged_frames(run)], None
    node_id = int(run_config.get("node_id", 0))
    host_ids = {frame_id(name, node_id) for name in HOST_MESSAGES}
    logged = [(frame_of(data), data["direction"]) for topic, _t, data in RunScan(path) if topic == CAN_FRAMES_TOPIC]
    kept = [(frame, direction) for frame, direction in logged
            if direction == "tx" or frame.arbitration_id not in host_ids or frame.is_extended_id]
    return [frame for frame, _ in kept], [direction == "tx" and frame.arbitration_id not in host_ids
                                          for frame, direction in kept]


def unconfigured(path: str | Path, run: RunData) -> str:
    """Why the MCAP ``path`` (read as ``run``) holds no run_config to replay with: not MCAP, cut, or not a HIL run."""
    if not starts_as_mcap(path):
        return f"{path}: not an MCAP file"
    if not run.complete:
        return f"{cut_note(path)} before its run_config record: nothing to replay"
    return f"{path}: no run_config metadata with a controller_config; not a `flexlink hil run` or `deploy run` MCAP"


def replay_capture(path: str | Path, run_config: Mapping[str, Any], controller: str | None = None,
                   settings: Mapping[str, Any] | None = None, key: Key | None = None) -> ReplayResult:
    """Replay a CAN capture (``hil.logs.capture``: candump ``.log``, ``.asc``, ``.blf``, ``.trc``), e.g. of the
    C firmware on a drive talking to its host, through a fresh controller built from ``run_config`` (the
    form ``hil.rig.run.run_config_of`` gives a scenario). Offline: the frames are fed as recorded."""
    return replay_frames(read_capture(path), run_config, str(path), True, controller, settings, key)


def replay_frames(frames: Sequence[can.Message], run_config: Mapping[str, Any], source: str, complete: bool,
                  controller: str | None = None, settings: Mapping[str, Any] | None = None,
                  key: Key | None = None, weights: Weights | None = None,
                  outputs: Sequence[bool] | None = None,
                  on_node: Callable[[ControllerNode], None] | None = None) -> ReplayResult:
    """Feed ``frames`` (bus order, bus timestamps [s]) through a fresh node and compare its answers with theirs
    (``outputs``: which frames the recorded node sent, a deploy run's; ``feed_deploy``)."""
    kind = controller or run_config["controller"]
    settings = dict(settings or {})
    node = replay_node(run_config, kind, settings, key, weights)
    if on_node is not None:
        on_node(node)
    if outputs is None:
        replayed = feed(node, frames)
    else:  # a fresh link's torque frames (of a copy: the node's own link keeps its state) give their ids
        replayed = feed_deploy(node, frames, outputs, drive_link_of(run_config, node.controller.config).torque_frames(0.0, 0.0))
    node_id = int(run_config.get("node_id", 0))
    key = _by_sample if outputs is None else _by_place
    torque = _compare_torque(_recorded(frames, node_id, TORQUE), replayed[TORQUE], key)
    acks = _compare_acks(_recorded(frames, node_id, ACK), replayed[ACK])
    return ReplayResult(mcap=source, complete_file=complete, controller=kind, settings=settings, **torque, **acks)


def replay_node(run_config: Mapping[str, Any], kind: str, settings: Mapping[str, Any],
                key: Key | None = None, weights: Weights | None = None) -> ControllerNode:
    """A fresh controller node as the run's ``flexlink controller`` (or ``deploy run``) built it: ``settings``
    override fields; ``key`` None: MACs trusted, freshness checked; ``weights``: the run's initial weights (None:
    drawn from ``weight_seed``); a deploy run's node speaks its drive profile (``drive_link_of``)."""
    config = dataclasses.replace(config_from_dict(run_config["controller_config"]), **settings)
    plant = Plant(plant_config_from_dict(run_config["plant_config"])) if kind == "baseline" else None
    lockstep = run_config.get("timing") == "lockstep"
    return ControllerNode(build_controller(kind, config, plant, weights), int(run_config.get("node_id", 0)), key=key,
                          sensor_timeout_s=LOCKSTEP_SENSOR_TIMEOUT_S if lockstep else None,
                          drive=drive_link_of(run_config, config))


def drive_link_of(run_config: Mapping[str, Any], config: ControllerConfig) -> DriveLink | None:
    """The drive link of a deploy run's recorded ``drive`` profile (None: the flexlink profile of a HIL run)."""
    drive = run_config.get("drive") or {}
    if drive.get("profile", "flexlink") == "flexlink":
        return None
    return controller_link(DriveSettings(**drive), config.encoder_counts_per_rev, config.period_s,
                           config.torque_limit_nm)


def recorded_weights(run: RunData) -> Weights | None:
    """The initial weights a run's MCAP carries as its ``weights.npz`` attachment (a deploy run with a weights
    file), else None."""
    data = run.attachments.get(WEIGHTS_ATTACHMENT)
    if data is None:
        return None
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / WEIGHTS_ATTACHMENT
        path.write_bytes(data)
        return Weights.load(path)


def feed(node: ControllerNode, frames: Iterable[can.Message]) -> dict[str, list[bytes]]:
    """Every recorded frame through ``node`` in order; the payloads of its TorqueCommand and ParamAck answers."""
    ids = {frame_id(name, node.encoder.node_id): name for name in (TORQUE, ACK)}
    answers: dict[str, list[bytes]] = {name: [] for name in ids.values()}
    for frame in frames:
        node.poll(frame.timestamp)
        for out in node.on_frame(frame, frame.timestamp):
            if out.arbitration_id in ids:
                answers[ids[out.arbitration_id]].append(bytes(out.data))
    return answers


def feed_deploy(node: ControllerNode, frames: Sequence[can.Message], outputs: Sequence[bool],
                torque_frames: Sequence[can.Message]) -> dict[str, list[bytes]]:
    """A deploy run's frames through ``node``; the payloads of its TorqueCommand and ParamAck answers.

    The node's own recorded frames are not fed: the node is polled at their timestamps, and only there. Those
    (SYNC, heartbeats, telemetry, disable frames) are the moments the recorded node was polled and did
    something, and a poll that does nothing changes nothing, so the replayed node's periodic work (a cia402
    master's SYNC schedule and counter, which the gauge pairing and the TorqueCommand's sample counter follow;
    the sensor timeout) happens at the same moments. Polling at a received frame's bus timestamp instead
    would run a SYNC earlier than the late loop of the recorded run did. The step answers (TorqueCommand, the
    drive's torque frame, of the ids in ``torque_frames``) are not poll moments (the step ran at ``on_frame``):
    skipped too.
    """
    ids = {frame_id(name, node.encoder.node_id): name for name in (TORQUE, ACK)}
    step_ids = set(ids) | {frame.arbitration_id for frame in torque_frames}
    answers: dict[str, list[bytes]] = {name: [] for name in ids.values()}
    for frame, output in zip(frames, outputs, strict=True):
        if output:
            if frame.arbitration_id not in step_ids:
                node.poll(frame.timestamp)
            continue
        for out in node.on_frame(frame, frame.timestamp):
            if out.arbitration_id in ids:
                answers[ids[out.arbitration_id]].append(bytes(out.data))
    return answers


def plant_config_from_dict(values: Mapping[str, Any]) -> PlantConfig:
    """A ``PlantConfig`` from its recorded JSON form (``dataclasses.asdict``, lists for tuples)."""
    values = dict(values)
    values["beam"] = BeamParams(**values["beam"])
    values["gauge_xi"] = tuple(values["gauge_xi"])
    for name in FAULT_FIELDS:
        values[name] = tuple(Fault(**f) for f in values.get(name, ()))
    values["plant_changes"] = tuple(PlantChange(c["at_s"], tuple((n, v) for n, v in c["values"]), c["ramp_s"])
                                    for c in values.get("plant_changes", ()))
    return PlantConfig(**values)


def parse_settings(assignments: Sequence[str]) -> dict[str, Any]:
    """``["learning_rate=0.1", "velocity_weight=2s/T"]`` -> ControllerConfig overrides, typed like the defaults."""
    defaults = ControllerConfig()
    settings: dict[str, Any] = {}
    for text in assignments:
        name, sep, value = text.partition("=")
        if not sep or not hasattr(defaults, name) or name == "formats":
            raise ValueError(f"setting {text!r}: expected FIELD=VALUE with a ControllerConfig field")
        settings[name] = _typed_like(getattr(defaults, name), value, name)
    return settings


def _typed_like(default: Any, text: str, name: str) -> Any:
    if isinstance(default, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"setting {name}={text!r}: expected true or false")
        return text.lower() in ("true", "1")
    if isinstance(default, tuple):
        return tuple(type(default[0])(v) for v in text.split(","))
    return type(default)(text)


def _recorded(frames: Iterable[can.Message], node_id: int, name: str) -> tuple[list[bytes], int]:
    """The recorded ``name`` payloads that pass the E2E check, and how many did not."""
    wanted = frame_id(name, node_id)
    checker = Decoder(node_id, (name,))
    intact = [bytes(frame.data) for frame in frames
              if frame.arbitration_id == wanted and checker.decode(frame) is not None]
    return intact, checker.counters.received - checker.counters.accepted


def _by_sample(payloads: Sequence[bytes]) -> dict[int, bytes]:
    samples = SampleUnwrapper()
    return {samples.update(_signals(TORQUE, data)["sample_counter"]): data for data in payloads}


def _by_place(payloads: Sequence[bytes]) -> dict[int, bytes]:
    """Acks (and a deploy run's torque commands) by their place in the sender's sequence: the E2E rolling
    counter (byte 1, low nibble; the encoder's first is 0) unwrapped, so up to 15 acks lost in a row keep the rest in place."""
    places, place, counter = {}, -1, COUNTER_MODULUS - 1
    for data in payloads:
        rolling = data[1] & (COUNTER_MODULUS - 1)
        place += (rolling - counter) % COUNTER_MODULUS or COUNTER_MODULUS
        counter = rolling
        places[place] = data
    return places


def _signals(name: str, data: bytes | None) -> dict[str, int] | None:
    if data is None:
        return None
    return {k: int(v) for k, v in message(name).decode(data, decode_choices=False, scaling=False).items()}


def _differing(want: Mapping[int, bytes], got: Mapping[int, bytes]) -> list[int]:
    """The keys whose recorded payload the replay did not reproduce, in order."""
    return sorted(key for key, data in want.items() if got.get(key) != data)


def _compare_torque(recorded: tuple[list[bytes], int], replayed: list[bytes],
                    key: Callable[[Sequence[bytes]], dict[int, bytes]]) -> dict[str, Any]:
    intact, corrupted = recorded
    want, got = key(intact), key(replayed)
    differing = _differing(want, got)
    first = None
    if differing:
        sample = differing[0]
        first = TorqueMismatch(sample, want[sample].hex(), got[sample].hex() if sample in got else None,
                               _signals(TORQUE, want[sample]), _signals(TORQUE, got.get(sample)))
    return {"recorded": len(intact) + corrupted, "replayed": len(replayed), "compared": len(want),
            "mismatches": len(differing), "corrupted_recorded": corrupted, "not_recorded": len(set(got) - set(want)),
            "first_mismatch": first}


def _compare_acks(recorded: tuple[list[bytes], int], replayed: list[bytes]) -> dict[str, Any]:
    intact, corrupted = recorded
    want, got = _by_place(intact), dict(enumerate(replayed))
    differing = _differing(want, got)
    first = None
    if differing:
        index = differing[0]
        first = AckMismatch(index, want[index].hex(), got[index].hex() if index in got else None,
                            _signals(ACK, want[index]), _signals(ACK, got.get(index)))
    return {"acks_recorded": len(intact) + corrupted, "acks_replayed": len(replayed), "acks_compared": len(want),
            "ack_mismatches": len(differing), "acks_not_recorded": len(set(got) - set(want)),
            "first_ack_mismatch": first}
