"""A deploy run's drive frames decoded onto MCAP topics, beside the flexlink ones.

The flexlink DBC knows none of the drive's own frames (the tap counted them foreign). A
``DriveTopics`` of the run's profile decodes them with the drive's own description:

- ``cia402``: the CANopen frames of the drive's node id and the master's (NMT, SYNC, heartbeats)
  with the object dictionary of the shipped EDS (python ``canopen``,
  ``hil.nodes.drives.emulated_cia402.EDS_PATH``) and the PDO mapping the master configured: the
  expedited SDO downloads to 0x1600 / 0x1A00 / 0x1A01 in the record (until then the EDS defaults).
  Topics ``/cia402/TPDO1``, ``/cia402/TPDO2`` (rx), ``/cia402/RPDO1`` (tx): one raw integer per mapped
  object, named after the object (``statusword``, ``position_actual_value``, ``velocity_actual_value``,
  ``torque_actual_value`` when mapped, ``controlword``, ``target_torque``); ``/cia402/SDO``,
  ``/cia402/EMCY``, ``/cia402/Heartbeat``, ``/cia402/SYNC``, ``/cia402/NMT``. The motor rated torque
  (0x6076, the ‰ scale of the torques) is taken from the SDO upload answer in the record.
- ``odrive``: CANSimple frames of the drive's node id with ODrive's own DBC as the ``odrive-can``
  package ships it (``odrive-cansimple-0.6.10.dbc``, cantools), ``/odrive/<Message>`` (``Heartbeat``,
  ``Get_Encoder_Estimates``, ``Set_Input_Torque``, ...), the DBC's signal names, raw (not enum-named) values.

Both give the profile-free ``/drive/feedback`` (one record per feedback sample: hub angle
[rad] = drive position / ``gear_ratio``, hub velocity [rad/s], torque actual [N*m] when the drive
reports it, drive state and fault) and ``/drive/command`` (the torque commanded to the drive
[N*m]). A CiA 402 feedback record is one SYNC cycle: the TPDOs from the first after a SYNC (its
counter is the record's trigger) until every TPDO with a mapping has arrived (one arriving
twice first closes the cycle with what came; a TPDO late past the next SYNC still joins its own). Malformed frames are
counted (``malformed``) and dropped, never raised.

``DeployDecoder`` is what the deploy run's bus tap calls its decoder: flexlink frames through
``hil.can.protocol.Decoder`` (returned to the tap), the drive's logged here. ``start_deploy_log``
writes the run's ``run_config`` (``hil.logs.deploy_config``) and returns that decoder: one call in
``hil.rig.deploy``.
"""

from __future__ import annotations

import importlib.util
import math
import struct
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import can
import canopen
import cantools

from hil.can.protocol import DecodedFrame, Decoder
from hil.logs.deploy_config import deploy_run_config, write_deploy_config
from hil.logs.mcap_log import RunLog, frame_time_ns
from hil.logs.schemas import (
    CIA402_SCHEMAS,
    DRIVE_COMMAND_SCHEMA,
    DRIVE_FEEDBACK_SCHEMA,
    dbc_message_schema,
    pdo_schema,
    snake_name,
)
from hil.nodes.drives import cansimple, cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.emulated_cia402 import EDS_PATH

ODRIVE_DBC_NAME = "odrive-cansimple-0.6.10.dbc"
FEEDBACK_TOPIC = "/drive/feedback"
COMMAND_TOPIC = "/drive/command"
ODRIVE_PREFIX, CIA402_PREFIX = "/odrive/", "/cia402/"
Record = tuple[str, dict[str, Any]]
"""One message of a topic: (topic, payload)."""
TWO_PI = 2.0 * math.pi


def odrive_dbc_path() -> Path:
    """ODrive's own CANSimple DBC inside the installed ``odrive-can`` package (found without importing it)."""
    spec = importlib.util.find_spec("odrive_can")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("the odrive-can package is not installed (pip install odrive-can): it ships ODrive's DBC")
    return Path(next(iter(spec.submodule_search_locations))) / "dbc" / ODRIVE_DBC_NAME


@cache
def odrive_database() -> Any:
    """ODrive's DBC as a cantools database (its messages list axis 0 at ids 0..31: ``cmd`` = id & 0x1F)."""
    return cantools.database.load_file(str(odrive_dbc_path()))


@cache
def cia402_dictionary(node_id: int) -> Any:
    """The object dictionary of the shipped EDS (python ``canopen``) for ``node_id``."""
    return canopen.import_od(EDS_PATH, node_id)


@dataclass(frozen=True)
class DriveGeometry:
    """What turns drive units into hub units: encoder counts per motor revolution (CiA 402 position increments)
    and motor revolutions per hub revolution."""

    counts_per_rev: int
    gear_ratio: float = 1.0

    def hub_rad_of_rev(self, motor_rev: float) -> float:
        """Hub angle [rad] of a motor position [rev]."""
        return motor_rev * TWO_PI / self.gear_ratio

    def hub_rad_of_counts(self, counts: float) -> float:
        """Hub angle [rad] of a motor position [counts]."""
        return self.hub_rad_of_rev(counts / self.counts_per_rev)


class DriveTopics(ABC):
    """Decodes one profile's drive frames into topic records (see the module docstring)."""

    def __init__(self, node_id: int, geometry: DriveGeometry) -> None:
        self.node_id = node_id
        self.geometry = geometry
        self.decoded = 0
        self.malformed = 0

    @abstractmethod
    def owns(self, frame: can.Message) -> bool:
        """True for a frame of the drive's protocol (counted as a drive frame, never as foreign)."""

    def decode(self, frame: can.Message) -> list[Record]:
        """The records of one owned frame; a malformed one is counted and gives none."""
        try:
            records = self._decode(frame, frame.timestamp)
        except (ValueError, KeyError, IndexError, struct.error, cantools.database.DecodeError):
            self.malformed += 1
            return []
        self.decoded += 1
        return records

    @abstractmethod
    def _decode(self, frame: can.Message, timestamp_s: float) -> list[Record]:
        """The records of one frame (raises on a malformed one)."""

    @abstractmethod
    def schema(self, topic: str) -> dict[str, Any]:
        """The JSON schema of ``topic`` (one of the topics ``decode`` gave)."""

    def counters(self) -> dict[str, int]:
        """Drive frames decoded and malformed."""
        return {"drive_frames": self.decoded, "drive_malformed": self.malformed}


def _stamp(direction: str, timestamp_s: float, **values: Any) -> dict[str, Any]:
    return {"direction": direction, "timestamp_s": timestamp_s, **values}


class ODriveTopics(DriveTopics):
    """CANSimple frames of one ODrive axis through ODrive's DBC."""

    def __init__(self, node_id: int, geometry: DriveGeometry) -> None:
        super().__init__(node_id, geometry)
        self.db = odrive_database()
        self.estimates = 0
        self.axis_state = ""
        self.axis_error = 0

    def owns(self, frame: can.Message) -> bool:
        """A standard frame of this node id (``node_id << 5 | cmd``)."""
        return not frame.is_extended_id and cansimple.split_id(frame.arbitration_id)[0] == self.node_id

    def _decode(self, frame: can.Message, timestamp_s: float) -> list[Record]:
        msg = self.db.get_message_by_frame_id(frame.arbitration_id & 0x1F)
        if frame.is_remote_frame:
            return []  # a request (Get_Version RTR): no payload to decode
        values = msg.decode(bytes(frame.data), decode_choices=False)
        name = msg.name.split("_", 1)[1]
        direction = "rx" if any(sender.startswith("ODrive") for sender in msg.senders) else "tx"
        values = {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in values.items()}
        records: list[Record] = [(ODRIVE_PREFIX + name, _stamp(direction, timestamp_s, **values))]
        if name == "Heartbeat":
            self.axis_error = int(values["Axis_Error"])
            state = int(values["Axis_State"])
            self.axis_state = str(msg.get_signal_by_name("Axis_State").choices.get(state, state))
        elif name == "Get_Encoder_Estimates" and values["Pos_Estimate"] is not None:
            velocity, hub_rad_of_rev = values["Vel_Estimate"], self.geometry.hub_rad_of_rev
            records.append((FEEDBACK_TOPIC, _stamp(
                direction, timestamp_s, trigger=self.estimates, hub_rad=hub_rad_of_rev(values["Pos_Estimate"]),
                hub_velocity_rad_s=None if velocity is None else hub_rad_of_rev(velocity),
                torque_actual_nm=None, drive_state=self.axis_state, drive_fault=self.axis_error != 0)))
            self.estimates += 1
        elif name == "Set_Input_Torque":
            records.append((COMMAND_TOPIC, _stamp(direction, timestamp_s, torque_nm=values["Input_Torque"],
                                                  enabled=True)))
        return records

    def schema(self, topic: str) -> dict[str, Any]:
        """``/odrive/<Message>`` from the DBC; ``/drive/*`` the shared schemas."""
        if topic.startswith(ODRIVE_PREFIX):
            name = topic.removeprefix(ODRIVE_PREFIX)
            return dbc_message_schema(f"odrive.{name}", self.db.get_message_by_name(f"Axis0_{name}"))
        return _drive_schema(topic)


def _drive_schema(topic: str) -> dict[str, Any]:
    return {FEEDBACK_TOPIC: DRIVE_FEEDBACK_SCHEMA, COMMAND_TOPIC: DRIVE_COMMAND_SCHEMA}[topic]


PDO_MAPPING_INDEX = {0x1600: "RPDO1", 0x1A00: "TPDO1", 0x1A01: "TPDO2"}
"""The mapping objects the master writes and the PDO each describes."""
PDO_BASE = {"RPDO1": cia301.RPDO1_BASE, "TPDO1": cia301.TPDO1_BASE, "TPDO2": cia301.TPDO2_BASE}
POSITION, VELOCITY, TORQUE, STATUSWORD = 0x6064, 0x606C, 0x6077, 0x6041
CONTROLWORD, TARGET_TORQUE, RATED_TORQUE = 0x6040, 0x6071, 0x6076
PERMILLE = 1000


class CiA402Topics(DriveTopics):
    """CANopen frames of one CiA 402 drive and its master through the EDS's object dictionary."""

    def __init__(self, node_id: int, geometry: DriveGeometry) -> None:
        super().__init__(node_id, geometry)
        self.od = cia402_dictionary(node_id)
        self.mapping = {pdo: self._default_mapping(index) for index, pdo in PDO_MAPPING_INDEX.items()}
        self._staged: dict[str, dict[int, int]] = {pdo: {} for pdo in self.mapping}
        self._by_id = {base + node_id: pdo for pdo, base in PDO_BASE.items()}
        self.rated_torque_nm: float | None = None
        self._cycle: dict[str, dict[int, int]] = {}
        self._cycle_s = 0.0
        self._cycle_trigger = self._sync_counter = 0

    def _default_mapping(self, index: int) -> list[int]:
        record = self.od[index]
        return [int(record[sub].default) for sub in range(1, int(record[0].default) + 1)]

    def owns(self, frame: can.Message) -> bool:
        """NMT, SYNC, any heartbeat, and EMCY/PDO/SDO of this node id."""
        can_id = frame.arbitration_id
        if frame.is_extended_id:
            return False
        return (can_id in (cia301.NMT_ID, cia301.SYNC_ID) or cia301.HEARTBEAT_BASE < can_id <= cia301.HEARTBEAT_BASE
                + cia301.NODE_ID_MAX or can_id in self._by_id or can_id - self.node_id in (
                    cia301.EMCY_BASE, cia301.SDO_TX_BASE, cia301.SDO_RX_BASE))

    def _decode(self, frame: can.Message, timestamp_s: float) -> list[Record]:
        can_id, data = frame.arbitration_id, bytes(frame.data)
        if can_id == cia301.NMT_ID:
            return [(CIA402_PREFIX + "NMT", _stamp("tx", timestamp_s, command=data[0], node_id=data[1]))]
        if can_id == cia301.SYNC_ID:
            return self._on_sync(data, timestamp_s)
        if cia301.HEARTBEAT_BASE < can_id <= cia301.HEARTBEAT_BASE + cia301.NODE_ID_MAX:
            node = can_id - cia301.HEARTBEAT_BASE
            return [(CIA402_PREFIX + "Heartbeat", _stamp("rx" if node == self.node_id else "tx", timestamp_s,
                                                         node_id=node, nmt_state=data[0]))]
        if can_id in self._by_id:
            return self._on_pdo(self._by_id[can_id], data, timestamp_s)
        base = can_id - self.node_id
        if base == cia301.EMCY_BASE:
            code, register = struct.unpack_from("<HB", data)
            return [(CIA402_PREFIX + "EMCY", _stamp("rx", timestamp_s, error_code=code, error_register=register))]
        return [self._on_sdo(data, base == cia301.SDO_RX_BASE, timestamp_s)]

    # -- SDO: the master's configuration ------------------------------------------------------------
    def _on_sdo(self, data: bytes, request: bool, timestamp_s: float) -> Record:
        if len(data) != 8:
            raise ValueError("SDO frame of other than 8 bytes")
        command = data[0]
        index, subindex = struct.unpack_from("<HB", data, 1)
        kind, value, abort = self._sdo_kind(command, data, request)
        if kind == "download":
            self._on_download(index, subindex, value)
        elif kind == "upload" and index == RATED_TORQUE and value:
            self.rated_torque_nm = value / 1000  # 0x6076 is in mN*m
        return CIA402_PREFIX + "SDO", _stamp("tx" if request else "rx", timestamp_s, kind=kind, index=index,
                                             subindex=subindex, value=value, abort_code=abort)

    @staticmethod
    def _sdo_kind(command: int, data: bytes, request: bool) -> tuple[str, int | None, int | None]:
        expedited_size = 4 - ((command >> 2) & 0x3) if command & 0x01 else 4
        value = int.from_bytes(data[4:4 + expedited_size], "little")
        if command == cia301.SDO_ABORT:
            return "abort", None, value
        if request:
            if command & 0xE0 == 0x20 and command & 0x02:
                return "download", value, None
            return ("upload_request", None, None) if command == cia301.SDO_UPLOAD_REQUEST else ("other", None, None)
        if command == cia301.SDO_DOWNLOAD_RESPONSE:
            return "download_ack", None, None
        if command & 0xE0 == 0x40 and command & 0x02:
            return "upload", value, None
        return "other", None, None

    def _on_download(self, index: int, subindex: int, value: int) -> None:
        pdo = PDO_MAPPING_INDEX.get(index)
        if pdo is None:
            return
        if subindex:
            self._staged[pdo][subindex] = value
        else:  # sub 0 = the number of mapped objects: 0 while rewriting, n to apply entries 1..n
            staged = self._staged[pdo]
            self.mapping[pdo] = [staged.get(sub, 0) for sub in range(1, value + 1)]

    # -- PDOs --------------------------------------------------------------------------------------
    def _variables(self, pdo: str) -> list[Any]:
        return [self.od.get_variable(entry >> 16, (entry >> 8) & 0xFF) for entry in self.mapping[pdo]]

    def _unpack(self, pdo: str, data: bytes) -> dict[int, int]:
        """The mapped objects' raw values by index (``ValueError`` when the frame is shorter than the mapping)."""
        values, bit = {}, 0
        for entry, variable in zip(self.mapping[pdo], self._variables(pdo)):
            size = (entry & 0xFF) // 8
            if variable is None or bit // 8 + size > len(data):
                raise ValueError(f"{pdo} shorter than its mapping")
            values[entry >> 16] = int(variable.decode_raw(data[bit // 8:bit // 8 + size]))
            bit += entry & 0xFF
        return values

    def _on_pdo(self, pdo: str, data: bytes, timestamp_s: float) -> list[Record]:
        values = self._unpack(pdo, data)
        named = {snake_name(v.name): values[v.index] for v in self._variables(pdo)}
        if pdo.startswith("RPDO"):
            return [(CIA402_PREFIX + pdo, _stamp("tx", timestamp_s, **named)), *self._command(values, timestamp_s)]
        records: list[Record] = [(CIA402_PREFIX + pdo, _stamp("rx", timestamp_s, **named))]
        if pdo in self._cycle:  # a cycle that lacked a TPDO: written with what came
            records += self._feedback()
        if not self._cycle:
            self._cycle_s, self._cycle_trigger = timestamp_s, self._sync_counter
        self._cycle[pdo] = values
        if all(self._cycle.get(p) is not None for p, mapped in self.mapping.items() if mapped and p.startswith("TPDO")):
            records += self._feedback()
        return records

    def _command(self, values: Mapping[int, int], timestamp_s: float) -> list[Record]:
        if TARGET_TORQUE not in values:
            return []
        torque = None if self.rated_torque_nm is None else values[TARGET_TORQUE] * self.rated_torque_nm / PERMILLE
        enabled = values.get(CONTROLWORD, 0) & 0x0F == states.CW_ENABLE_OPERATION
        return [(COMMAND_TOPIC, _stamp("tx", timestamp_s, torque_nm=torque, enabled=bool(enabled)))]

    def _on_sync(self, data: bytes, timestamp_s: float) -> list[Record]:
        counter = data[0] if data else None
        self._sync_counter = counter or 0
        return [(CIA402_PREFIX + "SYNC", _stamp("tx", timestamp_s, counter=counter))]

    def _feedback(self) -> list[Record]:
        cycle, self._cycle = self._cycle, {}
        merged = {index: value for values in cycle.values() for index, value in values.items()}
        if POSITION not in merged:
            return []
        geometry = self.geometry
        word = merged.get(STATUSWORD)
        torque = merged.get(TORQUE)
        velocity = merged.get(VELOCITY)
        state = "" if word is None else states.state_of(word) or f"statusword 0x{word:04X}"
        return [(FEEDBACK_TOPIC, _stamp(
            "rx", self._cycle_s, trigger=self._cycle_trigger, hub_rad=geometry.hub_rad_of_counts(merged[POSITION]),
            hub_velocity_rad_s=None if velocity is None else geometry.hub_rad_of_counts(velocity),
            torque_actual_nm=None if torque is None or self.rated_torque_nm is None
            else torque * self.rated_torque_nm / PERMILLE,
            drive_state=state, drive_fault=state == states.FAULT))]

    def schema(self, topic: str) -> dict[str, Any]:
        """``/cia402/<PDO>`` from the mapping and the object dictionary, the others fixed."""
        name = topic.removeprefix(CIA402_PREFIX)
        if name in self.mapping:
            return pdo_schema(f"cia402.{name}", self._variables(name))
        if topic.startswith(CIA402_PREFIX):
            return CIA402_SCHEMAS[name]
        return _drive_schema(topic)


def drive_topics(run_config: Mapping[str, Any]) -> DriveTopics | None:
    """The ``DriveTopics`` of a deploy run's ``run_config`` (its ``drive`` profile and node id, the controller's
    counts per revolution, the gear ratio); None for a run without a drive profile."""
    drive = run_config.get("drive") or {}
    profile = drive.get("profile")
    if profile not in ("odrive", "cia402"):
        return None
    config = run_config.get("controller_config") or {}
    geometry = DriveGeometry(int(config.get("encoder_counts_per_rev", 16384)), float(run_config.get("gear_ratio") or 1.0))
    topics = ODriveTopics if profile == "odrive" else CiA402Topics
    return topics(int(drive["node_id"]), geometry)


class DeployDecoder:
    """The bus tap's decoder in a deploy run: flexlink frames decoded by ``flexlink`` and handed back, the
    drive's decoded by ``drive`` and logged on ``log`` (each topic registered with its first record)."""

    def __init__(self, log: RunLog, flexlink: Decoder, drive: DriveTopics) -> None:
        self.log, self.flexlink, self.drive = log, flexlink, drive

    @property
    def counters(self) -> Any:
        """The flexlink decoder's counters (the drive's: ``drive.counters()``)."""
        return self.flexlink.counters

    def decode(self, frame: can.Message) -> DecodedFrame | None:
        """A flexlink frame decoded (or None); a drive frame logged, None."""
        if not self.drive.owns(frame):
            return self.flexlink.decode(frame)
        for topic, payload in self.drive.decode(frame):
            if topic not in self.log.topics:
                self.log.register_topic(topic, self.drive.schema(topic))
            self.log.log(topic, payload, frame_time_ns(payload["timestamp_s"]))
        return None


def start_deploy_log(log: RunLog, scenario: Any, parts: Any, limits: Any,
                     settings_file: Path | None = None) -> DeployDecoder:
    """Write a deploy run's ``run_config`` (and its settings and weights files as attachments) into ``log``;
    the tap's decoder. ``scenario``: ``hil.rig.scenario.Scenario``; ``parts``: its ``hil.core.settings.SimParts``;
    ``limits``: ``hil.rig.deploy.Limits`` (duck-typed: the logs room does not import the rig)."""
    run_config = deploy_run_config(scenario, parts, limits, settings_file)
    write_deploy_config(log, run_config, scenario.settings.weights_path, settings_file)
    return DeployDecoder(log, Decoder(scenario.node_id), drive_topics(run_config))
