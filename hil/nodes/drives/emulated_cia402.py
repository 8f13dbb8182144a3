"""The ``cia402`` profile, plant side: the beam behind an emulated CiA 402 drive (CANopen slave)
and a separate emulated gauge node, both driven by the master's SYNC.

The drive is a python ``canopen`` ``LocalNode`` built from the shipped EDS
(``flexlink_cia402.eds``: identity 0x1018, heartbeat producer 0x1017, RPDO1 0x1400/0x1600,
TPDO1/2 0x1800/0x1801/0x1A00/0x1A01, the CiA 402 objects 0x6040..0x608F); its SDO server
(canopen's own) answers every expedited or segmented SDO; this node handles NMT, SYNC, the PDOs
(whatever mapping the master wrote, read back from the object dictionary) and the CiA 402 state
machine (``cia402_states``; controlword by SDO or RPDO). Units: position actual 0x6064 = the hub
encoder counts [increments], 0x608F = ``counts_per_rev`` increments per 1 rev; velocity actual
0x606C [increments/s] = the counts' difference over one period; target torque 0x6071 [‰ of the
motor rated torque 0x6076, mN*m], clamped to max torque 0x6072 [‰], applied on reception (RPDO
transmission type 255, or an SDO write) and only in OPERATION ENABLED with modes of operation
0x6060 = 10, which 0x6061 (modes of operation display) reflects.

What the drive does not run is answered as a drive answers it, by SDO abort: a mode other than 10,
a quick stop option code other than 0/2/6, a fault reaction option code other than 0/2, a disable
operation option code other than 0, a quick stop deceleration 0 (0x06090030 value range); any of
these while QUICK STOP ACTIVE or FAULT REACTION ACTIVE runs (0x08000022 device state); the PDO
rules of a CANopen stack (CANopenNode's): a mapping written while its PDO is valid or an entry
while its sub 0 is non-zero (0x06010000), more than 8 entries (0x06040042), a valid PDO's COB-ID
changed or transmission type 241..253 (0x06090030); an object that does not exist or is read-only
(canopen's server: 0x06020000, 0x06010002). An RPDO carrying such a value is counted
(``rpdo_rejected``) and dropped.

SYNC c (any NMT state but STOPPED: the motor does not stop in PRE-OPERATIONAL, and SDO-written
targets work there): once the drive reached OPERATION ENABLED, the plant samples: the synchronous
TPDOs (type n: every n-th SYNC, only in OPERATIONAL, as CiA 301 has it) carry sample k and the
gauge node sends GaugeFrame with ``sync_counter`` = c (the SYNC's counter byte, or the number of
SYNCs mod 256 for an empty SYNC). The RPDO answering it ends the sample at once (the torque holds
until the next RPDO); a sample still unanswered at the next SYNC is ended there. Outside OPERATION
ENABLED (a stop reaction running, or the torque off) the drive does not wait for a master: with no
SYNC for ``FREE_RUN_AFTER_PERIODS`` periods its own clock (``poll``) advances the plant, without
TPDOs or GaugeFrames (``free_run_periods``). Before OPERATION ENABLED the TPDOs carry the last
sampled position (0 before the first sample). The gauge node is a node of its own: it answers
every SYNC, also while the drive is not sampling (then with the last sampled strain, 0 before the
first sample), as a pre-flight check sees it; past ``sample_limit`` it is silent like the plant.

Stop reactions, executed on the drive's own encoder by the plant node's ``hil.nodes.safe_stop.SafeStop``
(``flexsim.stop_functions.DriveStop``; cause "drive", or "watchdog" for the RPDO timeout; ramp
0x6085 quick stop deceleration [increments/s^2], torque within 0x6072):

* quick stop (controlword bit 2 clear in OPERATION ENABLED) -> QUICK STOP ACTIVE, by 0x605A
  (default 2): 0 torque off at once, SWITCH ON DISABLED (STO); 2 the quick stop ramp, at standstill
  SWITCH ON DISABLED with the torque off (SS1); 6 the ramp, then standstill held in QUICK STOP
  ACTIVE (SS2), left by enable operation (transition 16) or disable voltage;
* a fault in OPERATION ENABLED or QUICK STOP ACTIVE: EMCY, then by 0x605E (default 2): 2 FAULT
  REACTION ACTIVE with the quick stop ramp, at standstill FAULT with the torque off (SS1); 0 FAULT at
  once, torque off (STO). A fault with the torque off goes to FAULT at once;
* disable operation, shutdown, disable voltage: torque off at once (0x605C = 0, STO).

Faults: ``drive_fault_at_s`` (plant time [s], once): EMCY 0x2310 (over-current). Watchdog: no RPDO
torque for ``watchdog_timeout_s`` of plant time in OPERATION ENABLED in NMT OPERATIONAL (EMCY
0x8250, RPDO timeout) or no SYNC for ``sync_timeout_s`` of wall time in OPERATION ENABLED (EMCY
0x8100, communication). FAULT holds zero torque until a fault reset (controlword bit 7 rising edge):
SWITCH ON DISABLED, EMCY 0x0000 (error reset), the watchdog re-armed. The heartbeat (0x700 + n)
goes out every 0x1017 ms of the ``poll`` clock, beside HeartbeatPlant.

Consumer heartbeat 0x1016 (CiA 301; entry = producer node id << 16 | time [ms], 0 = unused; the
EDS default watches the master, node 127, with ``CONSUMER_HEARTBEAT_MS``): an entry is monitored
from the first heartbeat of its producer; no heartbeat of it for its time on the ``poll`` clock is
the heartbeat event: a fault, EMCY 0x8130 (heartbeat error), with the fault reaction above; the
entry is monitored again from the producer's next heartbeat. The node serves as a standalone
emulated drive for any CANopen master (``flexlink plant --drive cia402``): ``run_on_sync`` is its
I/O loop.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from importlib.resources import files

import can
import canopen
from canopen import SdoAbortedError

from flexsim.stop_functions import StopFunction, StopSettings

from hil.can.contract import HEARTBEAT_PERIOD_S, SYNC_COUNTER_MODULUS
from hil.can.fault_injection import SendPath
from hil.can.protocol import receive_filters
from hil.can.secoc import Key
from hil.core.plant import Plant, SensorSample
from hil.core.reference import Reference
from hil.core.trajectory import Q15_ONE
from hil.nodes.drives import cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.cia402 import torque_nm_of_permille
from hil.nodes.plant_node import WATCHDOG_TIMEOUT_S, PlantNode
from hil.nodes.step_log import StepLog
from hil.nodes.timing import LatenessStats

EDS_PATH = str(files("hil.nodes.drives") / "flexlink_cia402.eds")
EMCY_OVER_CURRENT = 0x2310
EMCY_RPDO_TIMEOUT = 0x8250
EMCY_COMMUNICATION = 0x8100
EMCY_HEARTBEAT = 0x8130
CONSUMER_HEARTBEAT_MS = 300
"""The EDS default of 0x1016:1's time [ms] (three periods of the master's 100 ms heartbeat)."""
ERROR_REGISTER_GENERIC, ERROR_REGISTER_CURRENT, ERROR_REGISTER_COMMUNICATION = 0x01, 0x02, 0x10
TPDO_CHANNELS = ((0x1800, 0x1A00), (0x1801, 0x1A01))
RPDO_CHANNELS = ((0x1400, 0x1600),)
RECV_TIMEOUT_S = 0.001
ABORT_UNSUPPORTED_ACCESS = 0x0601_0000
ABORT_MAPPING_LENGTH = 0x0604_0042
ABORT_VALUE_RANGE = 0x0609_0030
ABORT_DEVICE_STATE = 0x0800_0022
QUICK_STOP_DISABLE, QUICK_STOP_RAMP, QUICK_STOP_RAMP_AND_STAY = 0, 2, 6
"""0x605A values the drive runs: disable drive function (STO); quick stop ramp (0x6085), then SWITCH ON
DISABLED (SS1); quick stop ramp and stay in QUICK STOP ACTIVE holding standstill (SS2)."""
FAULT_REACTION_DISABLE, FAULT_REACTION_RAMP = 0, 2
"""0x605E values the drive runs: disable drive function (STO); quick stop ramp (0x6085), then FAULT (SS1)."""
DISABLE_OPERATION_DISABLE = 0
"""0x605C: disable drive function (STO) is the only value the drive runs."""
FREE_RUN_AFTER_PERIODS = 2
"""Outside OPERATION ENABLED the drive's own clock advances the plant when no SYNC came for this many periods."""
_PDO_COMMUNICATION = {0x1400: 0x1600, 0x1800: 0x1A00, 0x1801: 0x1A01}
_PDO_MAPPING = {mapping: com for com, mapping in _PDO_COMMUNICATION.items()}
_STOPPING = (states.QUICK_STOP_ACTIVE, states.FAULT_REACTION_ACTIVE)


class _Outbox(canopen.Network):
    """A canopen network with no bus: what the node's SDO server sends is collected, not sent."""

    def __init__(self) -> None:
        super().__init__()
        self.frames: list[can.Message] = []

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self.frames.append(cia301.frame(can_id, bytes(data)))


def object_dictionary_node(node_id: int) -> canopen.LocalNode:
    """A plain python ``canopen`` ``LocalNode`` of the shipped EDS (no network)."""
    return canopen.LocalNode(node_id, EDS_PATH)


class EmulatedCiA402Plant(PlantNode):
    """The plant node in the ``cia402`` profile (see the module docstring)."""

    def __init__(self, plant: Plant, reference: Reference, node_id: int = 0, drive_node_id: int = 1,
                 watchdog_timeout_s: float = WATCHDOG_TIMEOUT_S, drive_fault_at_s: float | None = None,
                 sync_timeout_s: float | None = None, log: StepLog | None = None, *, key: Key,
                 consumer_heartbeat_s: float | None = None) -> None:
        """``consumer_heartbeat_s``: the time of 0x1016:1 [s] (None: the EDS default, ``CONSUMER_HEARTBEAT_MS``)."""
        super().__init__(plant, reference, node_id, watchdog_timeout_s, log, key=key)
        cia301.check_node_id(drive_node_id)
        if len(plant.config.gauge_xi) > 2:
            raise ValueError(f"gauge_xi has {len(plant.config.gauge_xi)} gauges; the GaugeFrame of the cia402 "
                             "profile carries at most 2")
        if sync_timeout_s is not None and not plant.config.period_s <= sync_timeout_s <= 10.0:
            raise ValueError(f"sync_timeout_s = {sync_timeout_s!r} is out of range; "
                             f"allowed {plant.config.period_s} <= sync_timeout_s <= 10 [s]")
        self.decoder.accept = {name: msg for name, msg in self.decoder.accept.items() if name == "HeartbeatController"}
        self.drive_node_id = drive_node_id
        self.drive_fault_at_s = drive_fault_at_s
        self.sync_timeout_s = sync_timeout_s
        self.network = _Outbox()
        self.od = canopen.LocalNode(drive_node_id, EDS_PATH)
        self.od.associate_network(self.network)
        self.od._write_callbacks.remove(self.od.nmt.on_write)  # the heartbeat is produced by ``poll``, no thread
        self.od.add_write_callback(self._on_write)
        self._put(0x608F, 1, "<I", plant.encoder.counts_per_rev)
        if consumer_heartbeat_s is not None:
            if not 0.001 <= consumer_heartbeat_s <= 65.535:
                raise ValueError(f"consumer_heartbeat_s = {consumer_heartbeat_s!r} is out of range; "
                                 "allowed 0.001 <= consumer_heartbeat_s <= 65.535 [s]")
            entry = self._get(0x1016, 1, "<I")
            self._put(0x1016, 1, "<I", entry & 0x00FF_0000 | round(consumer_heartbeat_s * 1000))
        self.nmt_state = cia301.STATE_PRE_OPERATIONAL
        self.state = states.SWITCH_ON_DISABLED
        self.sampling = False
        self.sample_limit: int | None = None
        self.syncs = 0
        self.gauge_syncs = 0
        self.sync_counter = 0
        self._last_strain = (0, 0)
        self.emcy_sent: list[int] = []
        self.torque_ignored = 0
        self.pending: list[can.Message] = [cia301.heartbeat(drive_node_id, cia301.STATE_BOOTUP)]
        self._fault_injected = False
        self._last_counts = 0
        self._last_sync_s: float | None = None
        self._producer_heard_s: dict[int, float] = {}
        """Last heartbeat [s, ``on_frame`` clock] of each producer a 0x1016 entry watches, while monitored."""
        self._next_drive_heartbeat_s: float | None = None
        self._next_idle_heartbeat_s: float | None = None
        self._now_s = 0.0
        self._last_tick_s: float | None = None
        self.rpdo_rejected = 0
        self.free_run_periods = 0
        self._free_running = False
        self._put(0x6041, 0, "<H", states.statusword(self.state))

    # -- the object dictionary --------------------------------------------------------------
    def _put(self, index: int, subindex: int, fmt: str, value: int) -> None:
        self.od.data_store.setdefault(index, {})[subindex] = struct.pack(fmt, value)

    def _get(self, index: int, subindex: int, fmt: str) -> int:
        return struct.unpack(fmt, self.od.get_data(index, subindex))[0]

    @property
    def rated_torque_nm(self) -> float:
        """Motor rated torque 0x6076 [N*m] (the object holds mN*m)."""
        return self._get(0x6076, 0, "<I") / 1000

    @property
    def operation_enabled(self) -> bool:
        """True in OPERATION ENABLED."""
        return self.state == states.OPERATION_ENABLED

    @property
    def ready_to_sample(self) -> bool:
        """The plant samples once the drive reached OPERATION ENABLED on a SYNC (any master enabled it)."""
        return self.sampling

    @property
    def awaiting_torque(self) -> bool:
        """Only an operation-enabled drive takes a torque."""
        return super().awaiting_torque and self.operation_enabled

    def _on_write(self, index: int, subindex: int, od: object, data: bytes) -> None:
        """Every write (SDO or RPDO), before it is stored: the controlword moves the state machine, the target
        torque applies; a value the drive does not run raises the SDO abort a drive answers with."""
        value = int.from_bytes(data, "little", signed=True) if len(data) <= 4 else 0
        if index == 0x6040:
            previous = self._get(0x6040, 0, "<H")
            self._set_state(states.next_state(self.state, struct.unpack("<H", data)[0], previous))
        elif index == 0x6071:
            self._on_torque(struct.unpack("<h", data)[0])
        elif index in (0x6060, 0x605A, 0x605C, 0x605E, 0x6085):
            self._check_drive_parameter(index, value)
        elif index in _PDO_COMMUNICATION or index in _PDO_MAPPING:
            self._check_pdo_parameter(index, subindex, int.from_bytes(data, "little"))

    def _check_drive_parameter(self, index: int, value: int) -> None:
        """0x6060 (mirrored into 0x6061), the option codes and 0x6085: values the drive does not run are out of
        range (0x06090030); none changes while a stop reaction runs on it (0x08000022)."""
        allowed = {0x6060: (states.MODE_CYCLIC_SYNCHRONOUS_TORQUE,),
                   0x605A: (QUICK_STOP_DISABLE, QUICK_STOP_RAMP, QUICK_STOP_RAMP_AND_STAY),
                   0x605C: (DISABLE_OPERATION_DISABLE,), 0x605E: (FAULT_REACTION_DISABLE, FAULT_REACTION_RAMP)}
        if self.state in _STOPPING:
            raise SdoAbortedError(ABORT_DEVICE_STATE)
        if (value not in allowed[index]) if index in allowed else value <= 0:
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        if index == 0x6060:
            self._put(0x6061, 0, "<b", value)

    def _check_pdo_parameter(self, index: int, subindex: int, value: int) -> None:
        """The PDO rules of a CANopen stack (CANopenNode's): a mapping changes only while its PDO is invalid and
        its sub 0 is 0 (else 0x06010000), at most 8 entries (0x06040042); a valid PDO keeps its COB-ID and
        transmission types 241..253 do not exist (0x06090030)."""
        if index in _PDO_MAPPING:
            if not self._get(_PDO_MAPPING[index], 1, "<I") & cia301.PDO_INVALID:
                raise SdoAbortedError(ABORT_UNSUPPORTED_ACCESS)
            if subindex == 0 and value > 8:
                raise SdoAbortedError(ABORT_MAPPING_LENGTH)
            if subindex and self._get(index, 0, "<B"):
                raise SdoAbortedError(ABORT_UNSUPPORTED_ACCESS)
        elif subindex == 1:
            cob = self._get(index, 1, "<I")
            if not cob & cia301.PDO_INVALID and (value ^ cob) & 0x3FFF_FFFF:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
        elif subindex == 2 and 241 <= value <= 253:
            raise SdoAbortedError(ABORT_VALUE_RANGE)

    def _set_state(self, state: str) -> None:
        """Move to ``state``; entering QUICK STOP ACTIVE starts the quick stop 0x605A asks for, and it decides
        whether enable operation may end it (only while it holds standstill, option code 6)."""
        if state == self.state:
            return
        if self.state == states.QUICK_STOP_ACTIVE and state == states.OPERATION_ENABLED and (
                self._get(0x605A, 0, "<h") != QUICK_STOP_RAMP_AND_STAY):
            return
        if self.state == states.FAULT:  # fault reset: clear, re-arm, tell the bus
            self._put(0x603F, 0, "<H", 0)
            self._put(0x1001, 0, "<B", 0)
            self.tripped = False
            self._last_valid_s = self.time_s
            self._emcy(0, 0)
        if state == states.QUICK_STOP_ACTIVE:
            code = self._get(0x605A, 0, "<h")
            if code == QUICK_STOP_DISABLE:
                self.request_stop("drive", StopFunction.STO)
                state = states.SWITCH_ON_DISABLED
            else:
                self._start_stop(StopFunction.SS1 if code == QUICK_STOP_RAMP else StopFunction.SS2)
        if state == states.OPERATION_ENABLED:
            self.safe_stop.end(self.time_s)  # re-enabled: the stop of before (if any) ends
            if not self.tripped:
                self._last_valid_s = self.time_s
        elif state not in _STOPPING and self.safe_stop.active and not self.safe_stop.drive.torque_off:
            self.request_stop("drive", StopFunction.STO)  # disable voltage during a ramp: torque off at once
        if state != states.OPERATION_ENABLED:
            self.command_q15, self.command_nm = 0, 0.0
        self.state = state
        self._put(0x6041, 0, "<H", states.statusword(state))

    @property
    def fault_stop(self) -> StopFunction:
        """The stop of the plant node's watchdog (the RPDO timeout): the fault reaction 0x605E with the torque on."""
        ramp = self._get(0x605E, 0, "<h") == FAULT_REACTION_RAMP
        return StopFunction.SS1 if ramp and self.state in (states.OPERATION_ENABLED, states.QUICK_STOP_ACTIVE) \
            else StopFunction.STO

    def _start_stop(self, function: StopFunction) -> None:
        """Request ``function`` on the drive's encoder: the ramp at 0x6085 [increments/s^2], the torque within 0x6072
        (a running SS2 hold gives way to a fault reaction's SS1)."""
        counts_per_rad = self.plant.encoder.counts_per_rev / (2 * math.pi)
        max_torque_nm = torque_nm_of_permille(self._get(0x6072, 0, "<H"), self.rated_torque_nm)
        self.safe_stop.drive.settings = StopSettings(deceleration_rad_s2=self._get(0x6085, 0, "<I") / counts_per_rad,
                                                     torque_limit_nm=max(max_torque_nm, 1e-6))
        if self.safe_stop.active and self.safe_stop.drive.function not in (function, StopFunction.STO):
            self.safe_stop.end(self.time_s)
        self.request_stop("drive", function)

    def _fault(self, error_code: int, error_register: int) -> None:
        """A fault: EMCY, then the fault reaction 0x605E: with torque on, the quick stop ramp in FAULT REACTION
        ACTIVE (code 2) or at once FAULT with the torque off (code 0, or no torque on)."""
        if self.state in (states.FAULT, states.FAULT_REACTION_ACTIVE):
            return
        torque_on = self.state in (states.OPERATION_ENABLED, states.QUICK_STOP_ACTIVE)
        if torque_on and self._get(0x605E, 0, "<h") == FAULT_REACTION_RAMP:
            self._start_stop(StopFunction.SS1)
            self._set_state(states.FAULT_REACTION_ACTIVE)
        else:
            if torque_on:
                self.request_stop("drive", StopFunction.STO)
            self._set_state(states.FAULT)
        self._put(0x603F, 0, "<H", error_code)
        self._put(0x1001, 0, "<B", error_register)
        self._emcy(error_code, error_register)

    def _emcy(self, error_code: int, error_register: int) -> None:
        self.emcy_sent.append(error_code)
        self.pending.append(cia301.emcy(self.drive_node_id, error_code, error_register))

    def _on_torque(self, permille: int) -> None:
        """Target torque [‰]: applied in OPERATION ENABLED with mode 10, ends the sample it answers."""
        mode = self._get(0x6060, 0, "<b")
        if not self.operation_enabled or self.tripped or mode != states.MODE_CYCLIC_SYNCHRONOUS_TORQUE:
            self.torque_ignored += permille != 0
            return
        limit = self._get(0x6072, 0, "<H")
        torque_nm = torque_nm_of_permille(max(-limit, min(limit, permille)), self.rated_torque_nm)
        q15 = max(-Q15_ONE, min(Q15_ONE - 1, round(torque_nm / self.plant.config.torque_limit_nm * Q15_ONE)))
        if self.in_sample:
            self.accept_answer(q15, torque_nm, self._now_s)
        else:
            self.command_q15, self.command_nm = q15, torque_nm
            self._last_valid_s = self.time_s

    # -- frames in ----------------------------------------------------------------------------
    def receive_filters(self) -> list[dict[str, int | bool]]:
        """HeartbeatController of the flexlink node id, NMT, SYNC, this drive's SDO request and RPDO1 ids
        and the CANopen heartbeats (0x700..0x77F, for the consumer heartbeat 0x1016)."""
        ids = (cia301.NMT_ID, cia301.SYNC_ID, cia301.SDO_RX_BASE + self.drive_node_id,
               cia301.RPDO1_BASE + self.drive_node_id)
        return [*receive_filters(("HeartbeatController",), self.node_id),
                *({"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids),
                {"can_id": cia301.HEARTBEAT_BASE, "can_mask": 0x780, "extended": False}]

    def on_frame(self, frame: can.Message, now_s: float) -> list[can.Message]:
        """NMT, SYNC, SDO and RPDOs of this drive; the frames to send at once (TPDOs, SDO answers, ...)."""
        if frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame:
            return []
        self._now_s = now_s
        can_id, data = frame.arbitration_id, bytes(frame.data)
        frames: list[can.Message] = []
        if can_id == cia301.NMT_ID and len(data) >= 2 and data[1] in (0, self.drive_node_id):
            self._on_nmt(data[0])
        elif can_id == cia301.SYNC_ID:
            frames = self._on_sync(data[0] if data else None, now_s)
        elif can_id == cia301.SDO_RX_BASE + self.drive_node_id and len(data) == 8:
            if self.nmt_state != cia301.STATE_STOPPED:
                self.od.sdo.on_request(can_id, data, now_s)
        elif cia301.HEARTBEAT_BASE < can_id <= cia301.HEARTBEAT_BASE + cia301.NODE_ID_MAX:
            if data and can_id - cia301.HEARTBEAT_BASE in self.consumer_heartbeats():
                self._producer_heard_s[can_id - cia301.HEARTBEAT_BASE] = now_s
        elif self.nmt_state == cia301.STATE_OPERATIONAL and self._on_rpdo(can_id, data):
            if self.in_sample and self.answered:
                frames = self.end_sample()
        else:
            super().on_frame(frame, now_s)
        return [*self._take_pending(now_s), *frames]  # an EMCY wins arbitration over the TPDOs (lower id)

    def _take_pending(self, now_s: float) -> list[can.Message]:
        out = [*self.network.frames, *self.pending]
        self.network.frames, self.pending = [], []
        for message in out:
            message.timestamp = now_s
        return out

    def consumer_heartbeats(self) -> dict[int, float]:
        """Producer node id -> consumer time [s] of each used 0x1016 entry (node id and time non-zero)."""
        entries = {}
        for sub in range(1, self._get(0x1016, 0, "<B") + 1):
            entry = self._get(0x1016, sub, "<I")
            node, time_ms = (entry >> 16) & 0x7F, entry & 0xFFFF
            if node and time_ms:
                entries[node] = time_ms / 1000
        return entries

    def _check_consumer_heartbeats(self, now_s: float) -> None:
        """The heartbeat event of every monitored producer silent for its consumer time."""
        for node, time_s in self.consumer_heartbeats().items():
            heard_s = self._producer_heard_s.get(node)
            if heard_s is not None and now_s - heard_s > time_s:
                del self._producer_heard_s[node]  # monitored again from its next heartbeat
                self._fault(EMCY_HEARTBEAT, ERROR_REGISTER_GENERIC | ERROR_REGISTER_COMMUNICATION)

    def _on_nmt(self, command: int) -> None:
        if command == cia301.NMT_START:
            self.nmt_state = cia301.STATE_OPERATIONAL
        elif command == cia301.NMT_STOP:
            self.nmt_state = cia301.STATE_STOPPED
        elif command == cia301.NMT_PRE_OPERATIONAL:
            self.nmt_state = cia301.STATE_PRE_OPERATIONAL
        elif command in (cia301.NMT_RESET_NODE, cia301.NMT_RESET_COMMUNICATION):
            last = 0x9FFF if command == cia301.NMT_RESET_NODE else 0x1FFF  # application and communication / communication
            for index in [i for i in self.od.data_store if 0x1000 <= i <= last and i not in (0x1001, 0x6041, 0x608F)]:
                del self.od.data_store[index]
            self.nmt_state = cia301.STATE_PRE_OPERATIONAL
            self.pending.append(cia301.heartbeat(self.drive_node_id, cia301.STATE_BOOTUP))

    def _on_rpdo(self, can_id: int, data: bytes) -> bool:
        """Write the objects an RPDO maps (asynchronous: applied at once); False when no RPDO has ``can_id``."""
        for com, mapping in RPDO_CHANNELS:
            cob = self._get(com, 1, "<I")
            if cob & cia301.PDO_INVALID or cob & 0x7FF != can_id:
                continue
            offset = 0
            for index, subindex, size in self._mapping(mapping):
                if offset + size > len(data):
                    return True
                try:
                    self.od.set_data(index, subindex, data[offset:offset + size])
                except SdoAbortedError:  # a value the drive does not take: counted, dropped (no SDO to answer)
                    self.rpdo_rejected += 1
                offset += size
            return True
        return False

    def _mapping(self, mapping: int) -> list[tuple[int, int, int]]:
        """(index, subindex, bytes) of each object the PDO mapping object ``mapping`` lists."""
        entries = []
        for sub in range(1, self._get(mapping, 0, "<B") + 1):
            entry = self._get(mapping, sub, "<I")
            entries.append((entry >> 16, (entry >> 8) & 0xFF, (entry & 0xFF) // 8))
        return entries

    def _on_sync(self, counter: int | None, now_s: float) -> list[can.Message]:
        """SYNC: the gauge node answers every one; the drive (not in STOPPED) ends the open sample and, once it
        reached OPERATION ENABLED, samples the next, in PRE-OPERATIONAL as in OPERATIONAL (its TPDOs only in
        OPERATIONAL)."""
        self.gauge_syncs += 1
        self.sync_counter = (self.gauge_syncs % SYNC_COUNTER_MODULUS) if counter is None else counter
        if self.nmt_state == cia301.STATE_STOPPED:
            return [self._gauge_frame(self._last_strain, now_s)]
        self._last_sync_s = now_s
        self.syncs += 1
        frames = self.end_sample() if self.in_sample else []
        self.sampling |= self.operation_enabled
        if self.sampling and (self.sample_limit is None or self.plant.periods < self.sample_limit):
            self._last_tick_s = now_s
            return frames + self.begin_sample(now_s)
        idle_gauge = [] if self.sampling else [self._gauge_frame(self._last_strain, now_s)]  # none past sample_limit
        return frames + self._tpdos(now_s) + idle_gauge

    def _tpdos(self, now_s: float) -> list[can.Message]:
        """The synchronous TPDOs due at this SYNC (transmission type n: every n-th SYNC), only in OPERATIONAL."""
        frames = []
        if self.nmt_state != cia301.STATE_OPERATIONAL:
            return frames
        for com, mapping in TPDO_CHANNELS:
            cob, trans_type = self._get(com, 1, "<I"), self._get(com, 2, "<B")
            if cob & cia301.PDO_INVALID or not 1 <= trans_type <= 240 or self.syncs % trans_type:
                continue
            data = b"".join(self.od.get_data(i, s)[:size] for i, s, size in self._mapping(mapping))
            frames.append(cia301.frame(cob & 0x7FF, data, now_s))
        return frames

    # -- the sample ---------------------------------------------------------------------------
    def begin_sample(self, now_s: float, lateness_s: float | None = None) -> list[can.Message]:
        """A drive fault due at this plant time first, then the base node's sample."""
        if (self.drive_fault_at_s is not None and not self._fault_injected and self.operation_enabled
                and self.time_s >= self.drive_fault_at_s - 1e-9):
            self._fault_injected = True
            self._fault(EMCY_OVER_CURRENT, ERROR_REGISTER_GENERIC | ERROR_REGISTER_CURRENT)
        return super().begin_sample(now_s, lateness_s)

    def _sensor_frames(self, sample: SensorSample, k: int, now_s: float) -> list[can.Message]:
        """The objects of sample k, then its TPDOs and GaugeFrame (none on the drive's own clock: no SYNC)."""
        counts = self._last_counts if sample.encoder_counts is None else sample.encoder_counts
        velocity = round((counts - self._last_counts) / self.plant.config.period_s) if k else 0
        self._last_counts = counts
        self._put(0x6064, 0, "<i", counts)
        self._put(0x606C, 0, "<i", velocity)
        self._put(0x6077, 0, "<h", round(self.command_nm / self.rated_torque_nm * 1000))
        self._last_strain = (*(code or 0 for code in sample.strain_adc), 0)[:2]
        if self._free_running:
            return []
        return [*self._tpdos(now_s), self._gauge_frame(self._last_strain, now_s)]

    def _gauge_frame(self, strain: tuple[int, int], now_s: float) -> can.Message:
        """The gauge node's GaugeFrame for the current SYNC: strain ADC codes of gauges 0 and 1."""
        return self.encoder.encode("GaugeFrame", {
            "sync_counter": self.sync_counter, "strain_adc_0": strain[0], "strain_adc_1": strain[1],
            "strain_fault": 0}, timestamp_s=now_s)

    def end_sample(self) -> list[can.Message]:
        """The end of a stop reaction first (its SS1 reached standstill with the torque off: SWITCH ON DISABLED after a
        quick stop with code 2, FAULT after the fault reaction), then the base node's end, which runs the stop on
        the drive's encoder; the RPDO watchdog runs only in OPERATION ENABLED in NMT OPERATIONAL (where RPDOs come)."""
        if self.state in _STOPPING and self.safe_stop.active and self.safe_stop.drive.torque_off:
            self._set_state(states.FAULT if self.state == states.FAULT_REACTION_ACTIVE else states.SWITCH_ON_DISABLED)
        pdo_watchdog = self.operation_enabled and self.nmt_state == cia301.STATE_OPERATIONAL
        if not pdo_watchdog and not self.tripped:
            self._last_valid_s = self.time_s
        return super().end_sample()

    def on_watchdog_trip(self) -> None:
        """No torque for the watchdog time: FAULT, EMCY RPDO timeout."""
        self._fault(EMCY_RPDO_TIMEOUT, ERROR_REGISTER_GENERIC | ERROR_REGISTER_COMMUNICATION)

    def summary(self) -> dict[str, object]:
        """The base node's summary and the drive's own state and counters (``drive``)."""
        return {**super().summary(), "drive": {
            "state": self.state, "nmt_state": cia301.NMT_STATE_NAMES.get(self.nmt_state, hex(self.nmt_state)),
            "emcy_sent": list(self.emcy_sent), "rpdo_rejected": self.rpdo_rejected,
            "free_run_periods": self.free_run_periods, "torque_ignored": self.torque_ignored}}

    def status_frames(self, now_s: float) -> list[can.Message]:
        """HeartbeatPlant and any EMCY due."""
        return [*super().status_frames(now_s), *self._take_pending(now_s)]

    # -- the clock of the I/O loop -------------------------------------------------------------
    def poll(self, now_s: float) -> list[can.Message]:
        """The heartbeat every 0x1017 ms, HeartbeatPlant every ``HEARTBEAT_PERIOD_S`` until the samples start
        (afterwards it goes with the samples), the consumer heartbeat 0x1016 and the SYNC-loss watchdog,
        on the loop's clock ``now_s`` [s]."""
        self._check_consumer_heartbeats(now_s)
        if not self.sampling and (self._next_idle_heartbeat_s is None or now_s >= self._next_idle_heartbeat_s):
            self._next_idle_heartbeat_s = now_s + HEARTBEAT_PERIOD_S
            self.pending.append(self.heartbeat(now_s))
        producer_ms = self._get(0x1017, 0, "<H")
        if producer_ms and (self._next_drive_heartbeat_s is None or now_s >= self._next_drive_heartbeat_s):
            self._next_drive_heartbeat_s = now_s + producer_ms / 1000
            self.pending.append(cia301.heartbeat(self.drive_node_id, self.nmt_state))
        silent = self._last_sync_s is not None and now_s - self._last_sync_s > (self.sync_timeout_s or float("inf"))
        if silent and self.operation_enabled and not self.tripped:
            self.tripped = True
            self.watchdog_trips += 1
            self._fault(EMCY_COMMUNICATION, ERROR_REGISTER_GENERIC | ERROR_REGISTER_COMMUNICATION)
        return [*self._free_run(now_s), *self._take_pending(now_s)]

    def _free_run(self, now_s: float) -> list[can.Message]:
        """The motor does not wait for a master: outside OPERATION ENABLED (a stop reaction running, torque off)
        with no SYNC for ``FREE_RUN_AFTER_PERIODS``, the drive's own clock advances the plant one period per
        period of ``now_s`` [s] (no TPDOs, no GaugeFrame: those answer a SYNC; the truth frames go out)."""
        period_s = self.plant.config.period_s
        if not self.sampling or self.operation_enabled or self._last_tick_s is None:
            return []
        if now_s - self._last_tick_s < FREE_RUN_AFTER_PERIODS * period_s - 1e-9 and not self._free_running:
            return []
        frames: list[can.Message] = []
        self._free_running = True
        while now_s - self._last_tick_s >= period_s - 1e-9 and (
                self.sample_limit is None or self.plant.periods < self.sample_limit):
            self._last_tick_s += period_s
            if self.in_sample:
                frames += self.end_sample()
            frames += self.begin_sample(now_s)
            frames += self.end_sample()
            self.free_run_periods += 1
        self._free_running = False
        return frames


def run_on_sync(node: EmulatedCiA402Plant, bus: can.BusABC, path: SendPath, steps: int,
                should_stop: Callable[[], bool], start_timeout_s: float, lateness: LatenessStats | None = None,
                silence_s: float = 2.0) -> bool:
    """The I/O loop of the SYNC-driven plant: answer frames as they come, ``poll`` in between.

    Returns False when no master enabled the drive within ``start_timeout_s``; otherwise runs
    ``steps`` samples, until ``should_stop()``, or until no SYNC came for ``silence_s`` [s] and no stop reaction
    of the drive runs (it runs on to its end on the drive's own clock).
    ``lateness`` (real time): each sample's SYNC arrival against ``first + k * period`` of
    ``time.monotonic()`` (the master's schedule as this node sees it).
    """
    node.sample_limit = steps
    period_s = node.plant.config.period_s
    start = time.monotonic()
    first_sample_s: float | None = None
    while not should_stop():
        message = bus.recv(timeout=RECV_TIMEOUT_S)
        now_s, mono_s = time.time(), time.monotonic()
        periods = node.plant.periods + node.in_sample
        out = [] if message is None else node.on_frame(message, now_s)
        if lateness is not None and node.plant.periods + node.in_sample > periods:  # a sample began
            first_sample_s = mono_s if first_sample_s is None else first_sample_s
            lateness.record(mono_s - first_sample_s - (node.plant.periods + node.in_sample - 1) * period_s)
        for frame in [*out, *node.poll(now_s)]:
            path.send(frame, node.time_s)
        path.release(node.time_s)
        if node.plant.periods >= steps and not node.in_sample:
            break
        if not node.sampling and mono_s - start > start_timeout_s:
            return False
        silent = node._last_sync_s is not None and now_s - node._last_sync_s > silence_s
        if node.sampling and silent and node.state not in _STOPPING:  # a stop reaction runs to its end
            break
    return node.sampling
