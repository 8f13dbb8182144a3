"""The ``cia402`` profile, controller side: a CiA 402 drive over CANopen, the controller its master.

Enable (``enable_frames``, then one SDO request per answer through ``poll``; expedited SDO only):
NMT pre-operational; RPDO1 (COB-ID 0x200 + n, transmission type 255: applied on reception) =
controlword 0x6040 u16 + target torque 0x6071 i16; TPDO1 (0x180 + n, type 1: every SYNC) =
statusword 0x6041 u16 + position actual 0x6064 i32 [increments]; TPDO2 (0x280 + n, type 1) =
velocity actual 0x606C i32 [increments/s] (10 bytes do not fit one PDO); modes of operation
0x6060 = 10 (cyclic synchronous torque); the motor rated torque 0x6076 [mN*m] is read (the ‰
scale) and max torque 0x6072 [‰] written as the controller's torque limit; the position encoder
resolution 0x608F (increments / motor revolutions) read and checked against ``counts_per_rev``;
producer heartbeat 0x1017 = ``HEARTBEAT_PRODUCER_MS``; communication cycle period 0x1006 [µs];
NMT start; then the state machine by SDO (read 0x6041, write 0x6040: fault reset 0x80, shutdown
0x06, switch on 0x07, enable operation 0x0F) until OPERATION ENABLED. SDO aborts, a missing SDO
answer within ``SDO_TIMEOUT_S`` or a wrong encoder resolution are drive faults.

Master heartbeat: from its first ``poll`` the link produces the master's own CANopen heartbeat
(0x700 + ``master_node_id``, default ``hil.can.id_plan.DEFAULT_MASTER_NODE_ID`` = 127, NMT state
OPERATIONAL) every ``MASTER_HEARTBEAT_PERIOD_S``, so that the drive's consumer heartbeat 0x1016
(an entry for node 127) trips the drive's fault reaction when the master stops. Node id 127 is
the highest CANopen node id: no drive at its default id (1) and no flexlink or gauge id
(0x680..0x6FF) collides with 0x77F; a drive configured to node id 127 is refused.

Running: the link sends SYNC with the CiA 301 counter (1..240) every ``period_s`` of ``now_s``
(``lockstep``: as soon as the torque answering the previous SYNC is out, or
``LOCKSTEP_SYNC_TIMEOUT_S`` after it when none came). The TPDO1 after SYNC c is one feedback
sample (position actual = hub encoder counts, trigger count = c); the gauge node answers the
same SYNC with GaugeFrame ``sync_counter`` = c. The answer is one RPDO1: controlword 0x0F and
target torque ``round(torque / rated * 1000)`` ‰ (clamped to max torque).

Faults (while enabled): an EMCY with a non-zero error code, a statusword reporting FAULT, the
drive leaving OPERATION ENABLED after reaching it, a heartbeat reporting an NMT state other
than OPERATIONAL, no heartbeat for ``heartbeat_timeout_s``. Disable: RPDO1 controlword 0x06
(shutdown: READY TO SWITCH ON, no torque), target torque 0; SYNC keeps running. The strain comes
from the gauge node (``hil.nodes.drives.gauge_node``).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

import can

from hil.can.id_plan import DEFAULT_MASTER_NODE_ID
from hil.nodes.drives import cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.gauge_node import DriveSample, GaugedDriveLink

HEARTBEAT_PRODUCER_MS = 100
HEARTBEAT_TIMEOUT_S = 0.35
"""Heartbeat consumer time: 3.5 producer periods."""
MASTER_HEARTBEAT_PERIOD_S = 0.1
"""The master's own heartbeat producer period [s] (what the drive's 0x1016 entry watches)."""
SDO_TIMEOUT_S = 0.5
LOCKSTEP_SYNC_TIMEOUT_S = 0.5
STATE_STEPS_MAX = 6
"""SDO statusword reads while walking to OPERATION ENABLED before the enable counts as failed."""
PERMILLE = 1000
TPDO1_TRANSMISSION_TYPE = 1
"""TPDO1's transmission type as the master writes it (0x1800:2): synchronous, every SYNC."""
TPDO1_MAPPING = (0x6041_0010, 0x6064_0020)
"""TPDO1's mapping as the master writes it (0x1A00:1..2): statusword u16, position actual i32."""


def torque_permille(torque_nm: float, rated_torque_nm: float, max_permille: int) -> int:
    """Target torque 0x6071 [‰ of rated torque] for ``torque_nm``, clamped to +-``max_permille``."""
    return max(-max_permille, min(max_permille, round(torque_nm / rated_torque_nm * PERMILLE)))


def torque_nm_of_permille(permille: int, rated_torque_nm: float) -> float:
    """The torque [N*m] a drive makes of ``permille`` ‰ of its rated torque."""
    return permille * rated_torque_nm / PERMILLE


def drive_torque_nm(rated_torque_nm: float, max_permille: int) -> Callable[[float], float]:
    """What the CiA 402 path makes of a commanded torque [N*m]: the ‰ quantisation, both ends."""
    return lambda torque_nm: torque_nm_of_permille(torque_permille(torque_nm, rated_torque_nm, max_permille),
                                                   rated_torque_nm)


@dataclass(frozen=True)
class _Sdo:
    """One step of the enable script: a write (``data``) or a read (``on_read`` gets the bytes)."""

    index: int
    subindex: int
    data: bytes | None = None
    on_read: Callable[[bytes], None] | None = None
    start_after: bool = False
    """NMT start once this write is answered (the end of the configuration)."""


def _u8(v: int) -> bytes:
    return struct.pack("<B", v)


def _u16(v: int) -> bytes:
    return struct.pack("<H", v)


def _u32(v: int) -> bytes:
    return struct.pack("<I", v)


class CiA402Link(GaugedDriveLink):
    """Controller side of one CiA 402 drive (see the module docstring)."""

    profile = "cia402"

    def __init__(self, node_id: int, counts_per_rev: int, period_s: float, torque_limit_nm: float, *,
                 lockstep: bool = False, heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
                 master_node_id: int = DEFAULT_MASTER_NODE_ID) -> None:
        super().__init__()
        cia301.check_node_id(node_id)
        if not isinstance(master_node_id, int) or not 1 <= master_node_id <= cia301.NODE_ID_MAX:
            raise ValueError(f"master_node_id = {master_node_id!r} is not allowed; "
                             f"allowed 1 <= master_node_id <= {cia301.NODE_ID_MAX}")
        if node_id == master_node_id:
            raise ValueError(f"cia402 node_id = {node_id} is the master's own node id; allowed 1 <= node_id <= "
                             f"{cia301.NODE_ID_MAX}, node_id != {master_node_id}")
        if not isinstance(counts_per_rev, int) or not 1 <= counts_per_rev <= 1 << 24:
            raise ValueError(f"counts_per_rev = {counts_per_rev!r} is not allowed; allowed 1 <= counts_per_rev <= 2**24")
        if not 1e-4 <= period_s <= 1.0:
            raise ValueError(f"period_s = {period_s!r} is not allowed; allowed 1e-4 <= period_s <= 1 [s]")
        if not (math.isfinite(torque_limit_nm) and torque_limit_nm > 0):
            raise ValueError(f"torque_limit_nm = {torque_limit_nm!r} is not allowed; allowed a torque > 0 [N*m]")
        self.node_id = node_id
        self.master_node_id = master_node_id
        self.counts_per_rev = counts_per_rev
        self.period_s = period_s
        self.torque_limit_nm = torque_limit_nm
        self.lockstep = lockstep
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.nmt_state: int | None = None
        self.statusword: int | None = None
        self.rated_torque_nm: float | None = None
        self.max_torque_permille = 0
        self.emcy_codes: list[int] = []
        self.syncs_sent = 0
        self._ids = {base + node_id for base in (cia301.EMCY_BASE, cia301.TPDO1_BASE, cia301.TPDO2_BASE,
                                                  cia301.SDO_TX_BASE, cia301.HEARTBEAT_BASE)}
        self._enabled = False
        self._running = False
        self._reached_operation = False
        self._fault: str | None = None
        self._controlword = states.CW_SHUTDOWN
        self._script: list[_Sdo] = []
        self._sdo_pending: _Sdo | None = None
        self._sdo_sent_s = 0.0
        self._state_steps = 0
        self._outbox: list[can.Message] = []
        self._sync_counter = 0
        self._next_sync_s: float | None = None
        self._cycle_done = True
        self._last_heartbeat_s: float | None = None
        self._next_master_heartbeat_s: float | None = None
        self._sampling = False
        self._encoder_increments = 0

    # -- frames in ------------------------------------------------------------------------
    def owns_drive(self, frame: can.Message) -> bool:
        """EMCY, TPDO1/2, SDO answers and the heartbeat of this drive's node id."""
        return not frame.is_extended_id and frame.arbitration_id in self._ids

    def drive_filters(self) -> list[dict[str, int | bool]]:
        """One exact filter per id ``owns_drive`` accepts."""
        return [{"can_id": can_id, "can_mask": 0x7FF, "extended": False} for can_id in sorted(self._ids)]

    def on_drive_frame(self, frame: can.Message, now_s: float) -> DriveSample | None:
        """TPDO1 -> a ``DriveSample`` once OPERATION ENABLED was reached; the rest updates state/faults."""
        if frame.is_remote_frame or frame.is_error_frame:
            return None
        base = frame.arbitration_id - self.node_id
        data = bytes(frame.data)
        if base == cia301.TPDO1_BASE and len(data) >= 6:
            return self._on_tpdo1(*struct.unpack_from("<Hi", data), now_s)
        if base == cia301.SDO_TX_BASE:
            self._on_sdo(frame, now_s)
        elif base == cia301.HEARTBEAT_BASE and data:
            self._on_heartbeat(data[0], now_s)
        elif base == cia301.EMCY_BASE and len(data) >= 3:
            code, register = struct.unpack_from("<HB", data)
            self.emcy_codes.append(code)
            if code and self._enabled:
                self._set_fault(f"EMCY 0x{code:04X} (error register 0x{register:02X})")
        return None

    def _on_tpdo1(self, word: int, position: int, now_s: float) -> DriveSample | None:
        self.statusword = word
        state = states.state_of(word)
        if self._running and self._enabled:
            if state == states.FAULT:
                self._set_fault(f"statusword 0x{word:04X}: FAULT")
            elif self._reached_operation and state != states.OPERATION_ENABLED:
                self._set_fault(f"statusword 0x{word:04X}: left OPERATION ENABLED ({state})")
        self._sampling |= state == states.OPERATION_ENABLED and self._running
        if not self._sampling:
            self._cycle_done = True
            return None
        return DriveSample(position, self._sync_counter)

    def _on_heartbeat(self, state: int, now_s: float) -> None:
        self.nmt_state, self._last_heartbeat_s = state, now_s
        if self._running and self._enabled and state != cia301.STATE_OPERATIONAL:
            self._set_fault(f"heartbeat: NMT state {cia301.NMT_STATE_NAMES.get(state, hex(state))}")

    def _on_sdo(self, frame: can.Message, now_s: float) -> None:
        response = cia301.decode_sdo_response(frame)
        pending = self._sdo_pending
        if response is None or pending is None or (response.index, response.subindex) != (pending.index, pending.subindex):
            return
        self._sdo_pending = None
        where = f"0x{pending.index:04X}:{pending.subindex:02X}"
        if response.abort_code:
            self._set_fault(f"SDO abort 0x{response.abort_code:08X} at {where}")
            return
        if pending.on_read is not None:
            pending.on_read(response.data)
        if pending.start_after:
            self._outbox.append(cia301.nmt(cia301.NMT_START, self.node_id, now_s))
        if self._fault is None:
            self._next_sdo(now_s)

    def _set_fault(self, reason: str) -> None:
        if self._fault is None:
            self._fault = reason
        self._script, self._sdo_pending = [], None

    # -- enable / disable -----------------------------------------------------------------
    def enable_frames(self, now_s: float) -> list[can.Message]:
        """NMT pre-operational and the first SDO of the enable script (module docstring)."""
        self._enabled, self._running, self._reached_operation, self._sampling = True, False, False, False
        self._fault, self._state_steps = None, 0
        self._last_heartbeat_s = now_s if self._last_heartbeat_s is None else self._last_heartbeat_s
        self._controlword = states.CW_SHUTDOWN
        self._script = self._configuration()
        self._next_sdo(now_s)
        return [cia301.nmt(cia301.NMT_PRE_OPERATIONAL, self.node_id, now_s), *self._take_outbox()]

    def _configuration(self) -> list[_Sdo]:
        n = self.node_id
        rpdo1, tpdo1, tpdo2 = cia301.RPDO1_BASE + n, cia301.TPDO1_BASE + n, cia301.TPDO2_BASE + n
        invalid = cia301.PDO_INVALID
        return [
            _Sdo(0x1400, 1, _u32(invalid | rpdo1)), _Sdo(0x1400, 2, _u8(255)), _Sdo(0x1600, 0, _u8(0)),
            _Sdo(0x1600, 1, _u32(0x6040_0010)), _Sdo(0x1600, 2, _u32(0x6071_0010)), _Sdo(0x1600, 0, _u8(2)),
            _Sdo(0x1400, 1, _u32(rpdo1)),
            _Sdo(0x1800, 1, _u32(invalid | tpdo1)), _Sdo(0x1800, 2, _u8(TPDO1_TRANSMISSION_TYPE)),
            _Sdo(0x1A00, 0, _u8(0)),
            *(_Sdo(0x1A00, sub, _u32(entry)) for sub, entry in enumerate(TPDO1_MAPPING, start=1)),
            _Sdo(0x1A00, 0, _u8(len(TPDO1_MAPPING))), _Sdo(0x1800, 1, _u32(tpdo1)),
            _Sdo(0x1801, 1, _u32(invalid | tpdo2)), _Sdo(0x1801, 2, _u8(1)), _Sdo(0x1A01, 0, _u8(0)),
            _Sdo(0x1A01, 1, _u32(0x606C_0020)), _Sdo(0x1A01, 0, _u8(1)), _Sdo(0x1801, 1, _u32(tpdo2)),
            _Sdo(0x6060, 0, struct.pack("<b", states.MODE_CYCLIC_SYNCHRONOUS_TORQUE)),
            _Sdo(0x6076, 0, on_read=self._on_rated_torque),
            _Sdo(0x608F, 1, on_read=self._on_encoder_increments),
            _Sdo(0x608F, 2, on_read=self._on_motor_revolutions),
            _Sdo(0x1017, 0, _u16(HEARTBEAT_PRODUCER_MS)),
            _Sdo(0x1006, 0, _u32(round(self.period_s * 1e6)), start_after=True),
            _Sdo(0x6041, 0, on_read=self._on_statusword),
        ]

    def _on_rated_torque(self, data: bytes) -> None:
        rated_mnm = int.from_bytes(data, "little")
        if rated_mnm == 0:
            self._set_fault("motor rated torque 0x6076 is 0 mN*m")
            return
        self.rated_torque_nm = rated_mnm / 1000
        self.max_torque_permille = min(0xFFFF, round(self.torque_limit_nm / self.rated_torque_nm * PERMILLE))
        self._script.insert(0, _Sdo(0x6072, 0, _u16(self.max_torque_permille)))

    def _on_encoder_increments(self, data: bytes) -> None:
        self._encoder_increments = int.from_bytes(data, "little")

    def _on_motor_revolutions(self, data: bytes) -> None:
        revolutions = int.from_bytes(data, "little")
        if revolutions == 0 or self._encoder_increments != self.counts_per_rev * revolutions:
            self._set_fault(f"position encoder resolution 0x608F = {self._encoder_increments} increments / "
                            f"{revolutions} rev; the controller needs {self.counts_per_rev} increments/rev")

    def _on_statusword(self, data: bytes) -> None:
        word = int.from_bytes(data, "little")
        self.statusword = word
        state = states.state_of(word)
        if state == states.OPERATION_ENABLED:
            self._controlword = states.CW_ENABLE_OPERATION
            self._running, self._reached_operation, self._cycle_done = True, True, True
            return
        command = states.command_towards_operation(state)
        self._state_steps += 1
        if command is None or self._state_steps > STATE_STEPS_MAX:
            self._set_fault(f"CiA 402 state machine stuck in {state or f'statusword 0x{word:04X}'}")
            return
        self._script += [_Sdo(0x6040, 0, _u16(command)), _Sdo(0x6041, 0, on_read=self._on_statusword)]

    def _next_sdo(self, now_s: float) -> None:
        if self._script:
            step = self._script.pop(0)
            self._outbox.append(self._sdo_frame(step, now_s))
            self._sdo_pending, self._sdo_sent_s = step, now_s

    def _sdo_frame(self, step: _Sdo, now_s: float) -> can.Message:
        if step.data is None:
            return cia301.sdo_upload(self.node_id, step.index, step.subindex, now_s)
        return cia301.sdo_download(self.node_id, step.index, step.subindex, step.data, now_s)

    def disable_frames(self, now_s: float) -> list[can.Message]:
        """RPDO1: shutdown (0x06), zero torque."""
        self._enabled = False
        self._script, self._sdo_pending = [], None
        self._controlword = states.CW_SHUTDOWN
        return [self._rpdo1(0, now_s)]

    # -- frames out -----------------------------------------------------------------------
    def torque_frames(self, torque_nm: float, now_s: float) -> list[can.Message]:
        """One RPDO1 (the current controlword; the torque only while enabled); ends the SYNC cycle."""
        self._cycle_done = True
        if not (self._enabled and self._running) or self.rated_torque_nm is None:
            return [self._rpdo1(0, now_s)]
        return [self._rpdo1(torque_permille(torque_nm, self.rated_torque_nm, self.max_torque_permille), now_s)]

    def _rpdo1(self, permille: int, now_s: float) -> can.Message:
        return cia301.frame(cia301.RPDO1_BASE + self.node_id, struct.pack("<Hh", self._controlword, permille), now_s)

    def poll(self, now_s: float) -> list[can.Message]:
        """The next SDO of the enable script, SYNC and the master's heartbeat when due, the heartbeat
        consumer and SDO timeouts; ``now_s`` [s, wall clock in both timings]."""
        if self._sdo_pending is not None and now_s - self._sdo_sent_s > SDO_TIMEOUT_S:
            pending = self._sdo_pending
            self._set_fault(f"no SDO answer for 0x{pending.index:04X}:{pending.subindex:02X} within {SDO_TIMEOUT_S} s")
        if (self._enabled and self._last_heartbeat_s is not None
                and now_s - self._last_heartbeat_s > self.heartbeat_timeout_s):
            self._set_fault(f"heartbeat lost (none for {self.heartbeat_timeout_s} s)")
        frames = self._take_outbox()
        if self._next_master_heartbeat_s is None or now_s >= self._next_master_heartbeat_s:
            self._next_master_heartbeat_s = now_s + MASTER_HEARTBEAT_PERIOD_S
            frames.append(cia301.heartbeat(self.master_node_id, cia301.STATE_OPERATIONAL, now_s))
        if self._running and self._sync_due(now_s):
            self._sync_counter = cia301.next_sync_counter(self._sync_counter)
            self.syncs_sent += 1
            self._cycle_done = False
            frames.append(cia301.sync(self._sync_counter, now_s))
        return frames

    def _sync_due(self, now_s: float) -> bool:
        """Real time: every ``period_s`` (re-based after a stall of more than a period); lock-step: once
        the previous cycle is answered, or ``LOCKSTEP_SYNC_TIMEOUT_S`` after the previous SYNC."""
        if self.lockstep:
            due = self._next_sync_s is None or self._cycle_done or now_s >= self._next_sync_s
            if due:
                self._next_sync_s = now_s + LOCKSTEP_SYNC_TIMEOUT_S
            return due
        if self._next_sync_s is not None and now_s < self._next_sync_s:
            return False
        behind = self._next_sync_s is None or now_s - self._next_sync_s > self.period_s
        self._next_sync_s = (now_s if behind else self._next_sync_s) + self.period_s
        return True

    def poll_due_s(self) -> float | None:
        """The next SYNC's time in real time (the I/O loop wakes for it); None in lock-step or before running."""
        return self._next_sync_s if self._running and not self.lockstep else None

    def _take_outbox(self) -> list[can.Message]:
        frames, self._outbox = self._outbox, []
        return frames

    @property
    def heard(self) -> bool:
        """True once a heartbeat (or boot-up) of this node arrived."""
        return self.nmt_state is not None

    @property
    def fault(self) -> str | None:
        """The fault seen since the last enable."""
        return self._fault
