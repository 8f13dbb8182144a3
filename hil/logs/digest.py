"""What a run report needs from an MCAP file, gathered in one pass that keeps no message.

``digest_run(path)`` streams a HIL or simulation log (``hil.logs.mcap_log.RunScan``) and keeps
only columns of numbers and counters, so reading an hour's log (about 400 MB of JSON messages)
needs tens of MB, not the GB that holding every message as a dict would:

- ``/plant/truth``: the trajectory columns (``TRUTH_COLUMNS``), 8 bytes a value;
- ``/timing``: lateness and round trip [s] (samples without a value left out);
- ``/can/frames``: every frame through a fresh ``hil.can.protocol.Decoder`` (the tap's counters
  recomputed), the first frame's log time (the run's time origin);
- ``/can/<Message>``: a count per message; the controller's state changes (HeartbeatController
  ``node_state``, TorqueCommand and TelemetryStatus ``controller_state``) in file order, which
  is the bus order the tap decoded them in; fault codes counted; the last TelemetryStatus and
  TelemetryTiming; the step times; a deploy run's drive topics (``/cia402/*``, ``/odrive/*``,
  ``/drive/*``) counted under their full name;
- ``/sim/controller``: the controller's state changes of a simulation log.

A deploy run's log (``run_config`` kind ``deploy``) also keeps, as columns: ``/drive/feedback`` (hub
angle, velocity, fault flag, trigger), ``/drive/command`` (torque to the drive), the host's
``/can/Setpoint`` and the gauge node's ``/can/GaugeFrame`` (``DEPLOY_COLUMNS``), decoded from
``/can/frames`` by the profile's ``hil.logs.drive_log.DriveTopics`` and the fresh ``Decoder`` (the
same decoders as the run's tap: the logged topics lag the raw frames by the tap's decode backlog, so a
killed run's file holds more raw frames than decoded ones); its drive frames are counted
(``drive_frames``), not as foreign, and the drive's fault reports (EMCY, ODrive axis error) too.

A HIL log without ``/plant/truth`` (a file cut before its first batch) is read a second
time by ``frame_fallback``: the trajectory rebuilt from the CAN frames and the round trip on the
tap's timestamps (see ``hil.logs.report``).
"""

from __future__ import annotations

import math
from array import array
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.c_params import config_from_dict
from hil.can.protocol import SAMPLE_COUNTER_MODULUS, Decoder, SampleCounterTracker, SampleUnwrapper
from hil.core.jsonvalue import json_or_text
from hil.logs.deploy_config import DEPLOY_KIND
from hil.logs.drive_log import CIA402_PREFIX, COMMAND_TOPIC, FEEDBACK_TOPIC, ODRIVE_PREFIX, DriveTopics, drive_topics
from hil.logs.mcap_log import CAN_FRAMES_TOPIC, DECODED_TOPIC_PREFIX, RunLog, RunScan, frame_of, frame_time_ns

TRUTH_TOPIC = "/plant/truth"
TIMING_TOPIC = "/timing"
SIM_STATE_TOPIC = "/sim/state"
SIM_CONTROLLER_TOPIC = "/sim/controller"
TRUTH_COLUMNS = ("time_s", "reference_rad", "hub_rad", "tip_rad", "torque_q15", "applied_torque_nm")
TIMING_KEYS = ("lateness_s", "roundtrip_s")
STATE_FIELDS = {"/can/HeartbeatController": "node_state", "/can/TorqueCommand": "controller_state",
                "/can/TelemetryStatus": "controller_state"}
FAULT_TOPICS = ("/can/TorqueCommand", "/can/TelemetryStatus")
MAX_TRUTH_GAP = 16
DEPLOY_COLUMNS = {
    FEEDBACK_TOPIC: ("t_ns", "trigger", "hub_rad", "hub_velocity_rad_s", "drive_fault"),
    COMMAND_TOPIC: ("t_ns", "torque_nm"),
    "/can/Setpoint": ("t_ns", "tip_setpoint_counts"),
    "/can/GaugeFrame": ("t_ns", "sync_counter", "strain_adc_0", "strain_adc_1"),
}
"""The deploy run's columns by topic (``t_ns``: log time [ns]; null values as NaN, booleans as 0/1)."""
DRIVE_TOPIC_PREFIXES = (CIA402_PREFIX, ODRIVE_PREFIX, "/drive/")
DRIVE_FAULT_FIELDS = {CIA402_PREFIX + "EMCY": "error_code", ODRIVE_PREFIX + "Heartbeat": "Axis_Error"}
"""The drive's own fault reports: an EMCY with an error code, an ODrive heartbeat with an axis error."""
DEPLOY_DIRECTIONS = {"/can/Setpoint": "tx"}
"""Only the host's own Setpoint frames (the deploy process is the host; an emulated drive sends its own)."""
"""Largest plausible jump of PlantTruthAngles' sample counter between frames kept (lost frames)."""


class Columns:
    """Named float columns filled a row at a time (``array('d')``: 8 bytes a value)."""

    def __init__(self, names: Iterable[str]) -> None:
        self._data = {name: array("d") for name in names}

    def append(self, row: Mapping[str, float]) -> None:
        """One row: a value for every column, by name."""
        for name, column in self._data.items():
            column.append(row[name])

    def __len__(self) -> int:
        return len(next(iter(self._data.values()), ()))

    def arrays(self) -> dict[str, np.ndarray]:
        """Every column as a float array."""
        return {name: np.array(column, dtype=float) for name, column in self._data.items()}


class StateChanges:
    """``(t_s, state)`` events reduced to the changes, as they arrive (time order is the caller's)."""

    def __init__(self) -> None:
        self.changes: list[tuple[float, int]] = []

    def add(self, t_s: float, state: int) -> None:
        """One event; kept only when ``state`` differs from the last change."""
        if not self.changes or self.changes[-1][1] != state:
            self.changes.append((t_s, state))


@dataclass
class RunDigest:
    """What ``digest_run`` kept of one log (see the module docstring)."""

    path: Path
    topics: list[str]
    metadata: dict[str, dict[str, Any]]
    complete: bool
    truth: dict[str, np.ndarray]
    timing: dict[str, np.ndarray] | None
    per_message: dict[str, int]
    tap_counters: dict[str, int]
    states: list[tuple[float, int]]
    faults: dict[int, int]
    last_status: dict[str, Any]
    last_timing: dict[str, Any]
    step_time_s: np.ndarray
    sim_states: list[tuple[float, int]] = field(default_factory=list)
    deploy: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    """``DEPLOY_COLUMNS`` of a deploy run (empty otherwise)."""
    start_ns: int | None = None
    """Log time of the first frame [ns]: the run's time origin."""
    drive_fault_reports: int = 0
    """A deploy run's drive fault reports (``DRIVE_FAULT_FIELDS``)."""

    @property
    def empty(self) -> bool:
        """True when the file held no message and no metadata (not an MCAP file, or cut in its header)."""
        return not self.topics and not self.metadata

    @property
    def kind(self) -> str:
        """``sim`` for a simulation log, ``deploy`` for a deploy run's, ``hil`` otherwise."""
        if SIM_STATE_TOPIC in self.topics:
            return "sim"
        return DEPLOY_KIND if (self.metadata.get("run_config") or {}).get("kind") == DEPLOY_KIND else "hil"


class _Gatherer:
    """The per-topic accumulators of one pass."""

    def __init__(self, scan: RunScan) -> None:
        self.scan = scan
        self.truth = Columns(TRUTH_COLUMNS)
        self.timing = {key: array("d") for key in TIMING_KEYS}
        self.per_message: Counter[str] = Counter()
        self.decoder: Decoder | None = None
        self.start_ns: int | None = None
        self.states, self.sim_states = StateChanges(), StateChanges()
        self.faults: Counter[int] = Counter()
        self.last: dict[str, dict[str, Any]] = {}
        self.step_time_s = array("d")
        self.drive: DriveTopics | None = None
        self.drive_frames = 0
        self.drive_fault_reports = 0
        self.deploy = {topic: Columns(names) for topic, names in DEPLOY_COLUMNS.items()}

    def add(self, topic: str, log_time_ns: int, data: dict[str, Any]) -> None:
        if topic == CAN_FRAMES_TOPIC:
            self._frame(log_time_ns, data)
        elif topic == TRUTH_TOPIC:
            self.truth.append(data)
        elif topic == TIMING_TOPIC:
            for key in TIMING_KEYS:
                if data.get(key) is not None:
                    self.timing[key].append(data[key])
        elif topic == SIM_CONTROLLER_TOPIC:
            self.sim_states.add(data["time_s"], int(data["controller_state"]))
        elif topic.startswith(DECODED_TOPIC_PREFIX):
            self._decoded(topic, log_time_ns, data)
        elif topic.startswith(DRIVE_TOPIC_PREFIXES):
            self.per_message[topic] += 1  # a deploy run's drive topics, by their full name

    def _frame(self, log_time_ns: int, data: dict[str, Any]) -> None:
        if self.decoder is None:
            self.start_ns = log_time_ns
            self.decoder = Decoder(node_id_of(self.scan.metadata))  # run_config precedes the first frame
            self.drive = drive_topics({k: json_or_text(v) for k, v in (self.scan.metadata.get("run_config") or {}).items()})
        frame = frame_of(data)
        if self.drive is not None and self.drive.owns(frame):
            self.drive_frames += 1
            for topic, payload in self.drive.decode(frame):
                self._deploy_row(topic, frame_time_ns(payload["timestamp_s"]), payload)
                fault_field = DRIVE_FAULT_FIELDS.get(topic)
                self.drive_fault_reports += bool(fault_field and payload.get(fault_field))
            return
        decoded = self.decoder.decode(frame)
        if self.drive is not None and decoded is not None:
            self._deploy_row(DECODED_TOPIC_PREFIX + decoded.name, log_time_ns,
                             {"direction": data["direction"], **decoded.physical()})

    def _deploy_row(self, topic: str, log_time_ns: int, payload: Mapping[str, Any]) -> None:
        """A deploy column row of ``topic`` (a topic of ``DEPLOY_COLUMNS``, in the direction wanted), else nothing."""
        columns = self.deploy.get(topic)
        if columns is not None and payload["direction"] == DEPLOY_DIRECTIONS.get(topic, payload["direction"]):
            columns.append({name: _number(log_time_ns if name == "t_ns" else payload[name])
                            for name in DEPLOY_COLUMNS[topic]})

    def _decoded(self, topic: str, log_time_ns: int, data: dict[str, Any]) -> None:
        self.per_message[topic.removeprefix(DECODED_TOPIC_PREFIX)] += 1
        if (state_field := STATE_FIELDS.get(topic)) is not None:
            start_ns = self.start_ns if self.start_ns is not None else log_time_ns
            self.states.add((log_time_ns - start_ns) * 1e-9, int(data[state_field]))
        if topic in FAULT_TOPICS and data["fault_code"]:
            self.faults[int(data["fault_code"])] += 1
        if topic in ("/can/TelemetryStatus", "/can/TelemetryTiming"):
            self.last[topic] = data
        if topic == "/can/TelemetryTiming":
            self.step_time_s.append(data["step_time_us"] * 1e-6)

    def digest(self) -> RunDigest:
        scan = self.scan
        return RunDigest(
            path=scan.path, topics=list(scan.topics),
            metadata={name: {k: json_or_text(v) for k, v in record.items()} for name, record in scan.metadata.items()},
            complete=scan.complete, truth=self.truth.arrays(),
            timing={k: np.array(v, dtype=float) for k, v in self.timing.items()} if TIMING_TOPIC in scan.topics else None,
            per_message=dict(sorted(self.per_message.items())),
            tap_counters=(self.decoder or Decoder(node_id_of(scan.metadata))).counters.as_dict()
            | ({"drive_frames": self.drive_frames} if self.drive is not None else {}),
            states=self.states.changes, faults=dict(sorted(self.faults.items())),
            last_status=self.last.get("/can/TelemetryStatus", {}), last_timing=self.last.get("/can/TelemetryTiming", {}),
            step_time_s=np.array(self.step_time_s, dtype=float), sim_states=self.sim_states.changes,
            deploy={topic: columns.arrays() for topic, columns in self.deploy.items() if len(columns)},
            start_ns=self.start_ns, drive_fault_reports=self.drive_fault_reports,
        )


def _number(value: Any) -> float:
    """A logged value as a float column entry (None: NaN; booleans 0/1)."""
    return math.nan if value is None else float(value)


def digest_run(path: str | Path) -> RunDigest:
    """One pass over ``path`` (finalised or truncated); see the module docstring."""
    scan = RunScan(path)
    gatherer = _Gatherer(scan)
    for topic, log_time_ns, data in scan:
        gatherer.add(topic, log_time_ns, data)
    return gatherer.digest()


class LiveDigest(_Gatherer):
    """The ``digest_run`` of a log gathered while it is written: a HIL run's report without reading its MCAP back.

    Set as the ``RunLog``'s ``observer``, it sees every message in file order; ``decoder`` is the decoder that
    checks every logged frame in that order (the bus tap's, ``hil.rig.tap.TapLog``), whose counters are those
    a fresh one recomputes from ``/can/frames``. ``digest()`` (once the log is closed) equals
    ``digest_run(log.path)`` (tested); None for a log it cannot stand in for (a drive profile's frames,
    decoded by the file's reader only, or a log not closed).
    """

    def __init__(self, log: RunLog, decoder: Decoder) -> None:
        super().__init__(RunScan(log.path))
        self._log = log
        self._tap_decoder = decoder
        self._supported = True

    def message(self, topic: str, log_time_ns: int, payload: Mapping[str, Any]) -> None:
        """A message as ``RunLog.log`` wrote it."""
        self.add(topic, log_time_ns, payload)

    def frame(self, log_time_ns: int) -> None:
        """A frame as ``RunLog.log_can`` wrote it (the tap's decoder checks it)."""
        if self.decoder is None:
            self.start_ns = log_time_ns
            self.decoder = self._tap_decoder
            self._supported = drive_topics({k: json_or_text(v) for k, v in
                                            (self._log.metadata.get("run_config") or {}).items()}) is None

    def digest(self) -> RunDigest | None:  # type: ignore[override]
        """What ``digest_run`` reads from the closed log; None when it cannot say (see the class docstring)."""
        if not self._log.closed:
            return None
        return self.so_far()

    def so_far(self) -> RunDigest | None:
        """What the log holds so far (``complete`` only once it is closed): e.g. a HIL run's trajectory and timing
        samples once the plant's last sample is logged, before the run's summary is; None where ``digest`` is."""
        if not self._supported:
            return None
        scan = self.scan
        scan.topics, scan.metadata, scan.complete = list(self._log.topics), dict(self._log.metadata), self._log.closed
        return super().digest()


def node_id_of(metadata: Mapping[str, Mapping[str, str]]) -> int:
    """The arm's node id from the ``run_config`` metadata record (0 when the file has none)."""
    record = metadata.get("run_config") or {}
    return int(json_or_text(record.get("node_id", "0")))


def frame_fallback(path: str | Path, run_config: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The trajectory from the CAN frames and the tap's round trips [s] (a second pass; see ``hil.logs.report``).

    Trajectory: tip/hub from PlantTruthAngles (truth frames whose sample counter does not advance
    by 1..``MAX_TRUTH_GAP`` are skipped: they carry no E2E), reference from the last Setpoint
    before it in the log's order (encoder counts; the bus order, not the timestamps: the frames of one UDS burst
    share one), the commanded torque of the sample's TorqueCommand held over samples without one. Round trip: SensorFrame -> TorqueCommand of the same sample, on the tap's timestamps.
    Empty without a ``controller_config`` in ``run_config``.
    """
    trajectory = Columns(TRUTH_COLUMNS)
    roundtrips = array("d")
    config = run_config.get("controller_config")
    if config is None:
        return trajectory.arrays(), np.zeros(0)
    config = config_from_dict(config)
    truths = Columns(("counter", "hub", "tip", "setpoint_counts"))
    setpoint_counts = 0
    torque_by_sample: dict[int, float] = {}
    unwrap, tracker = SampleUnwrapper(), SampleCounterTracker()
    sensor_s: dict[int, float] = {}
    for topic, _, data in RunScan(path):
        if topic == "/can/PlantTruthAngles":
            truths.append({"counter": data["sample_counter"], "hub": data["hub_angle_rad"],
                           "tip": data["tip_angle_rad"], "setpoint_counts": setpoint_counts})
        elif topic == "/can/Setpoint":
            setpoint_counts = data["tip_setpoint_counts"]
        elif topic == "/can/TorqueCommand":
            torque_by_sample[unwrap.update(int(data["sample_counter"]))] = float(data["torque_q15"])
            if (sent_s := sensor_s.pop(int(data["sample_counter"]), None)) is not None:
                roundtrips.append(data["timestamp_s"] - sent_s)
        elif topic == "/can/SensorFrame":
            sensor_s[tracker.update(int(data["counter"]))] = data["timestamp_s"]
    truth = truths.arrays()
    sample, torque = -1, 0.0
    for counter, hub_rad, tip_rad, counts in zip(truth["counter"], truth["hub"], truth["tip"], truth["setpoint_counts"]):
        reference_rad = counts * config.rad_per_count
        step = (int(counter) - sample) % SAMPLE_COUNTER_MODULUS
        if not 1 <= step <= MAX_TRUTH_GAP:
            continue
        sample += step
        torque = torque_by_sample.get(sample, torque / config.torque_limit_nm) * config.torque_limit_nm
        trajectory.append({"time_s": sample * config.period_s, "reference_rad": reference_rad, "hub_rad": hub_rad,
                           "tip_rad": tip_rad, "applied_torque_nm": torque,
                           "torque_q15": round(torque / config.torque_limit_nm * 32768)})
    return trajectory.arrays(), np.array(roundtrips, dtype=float)

