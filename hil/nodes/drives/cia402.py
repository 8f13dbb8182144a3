"""The ``cia402`` profile, controller side: a CiA 402 drive over CANopen, the controller its master.

Enable (``enable_frames``, then one SDO request per answer through ``poll``; expedited SDO only):
NMT pre-operational; RPDO1 (COB-ID 0x200 + n, transmission type 255: applied on reception) =
controlword 0x6040 u16 + target torque 0x6071 i16; TPDO1 (0x180 + n, type 1: every SYNC) =
statusword 0x6041 u16 + position actual 0x6064 i32 [increments]; TPDO2 (0x280 + n, type 1) =
velocity actual 0x606C i32 [increments/s] (10 bytes do not fit one PDO); modes of operation
0x6060 = 10 (cyclic synchronous torque); the motor rated torque 0x6076 [mN*m] is read (the ‰
scale); max torque 0x6072 [‰]: with ``keep_drive_limits`` (deploy, a real drive) read, never
written: the drive's limit N * 0x6072 * 0x6076 at the hub (``Gear``) below the controller's is a
``refusal`` (one line, nothing enabled), else target torques are clamped to the smaller; without it
(HIL: the emulated drive stands for the controller's own plant) written as the controller's limit;
quick stop option code 0x605A and quick stop deceleration 0x6085 read (an abort: not supported);
the position encoder resolution 0x608F (increments / motor revolutions) read and checked against
``counts_per_rev``; producer heartbeat 0x1017 = ``HEARTBEAT_PRODUCER_MS``; the drive's consumer
heartbeat 0x1016:1 armed for the master (``CONSUMER_HEARTBEAT_MS``); communication cycle period
0x1006 [µs]; NMT start, and from then SYNC every period (as a CANopen master produces it while the
network runs, so a drive's SYNC watchdog sees it before the enable; paused while the state machine
is walked, so the first sample in OPERATION ENABLED is the controller's); then the state machine by SDO
(read 0x6041, write 0x6040: fault reset = 0x00 then 0x80, a rising edge of bit 7; shutdown 0x06,
switch on 0x07, enable operation 0x0F) until OPERATION ENABLED. A FAULT (and EMCYs) before OPERATION
ENABLED is what the fault reset is for; a FAULT that persists through ``FAULT_RESETS_MAX`` resets is
a drive fault whose line gives the error code 0x603F. A request aborted with 0x08000022 (the device
state: e.g. the drive's own fault reaction still runs) is asked again every ``SDO_RETRY_S`` for up to
2 s. SDO aborts of required objects, a missing SDO answer within ``SDO_TIMEOUT_S`` or a wrong encoder
resolution are drive faults.

Master heartbeat: from its first ``poll`` the link produces the master's own CANopen heartbeat
(0x700 + ``master_node_id``, default ``hil.can.id_plan.DEFAULT_MASTER_NODE_ID`` = 127, NMT state
OPERATIONAL) every ``MASTER_HEARTBEAT_PERIOD_S``, so that the drive's consumer heartbeat 0x1016
(an entry for node 127) trips the drive's fault reaction when the master stops. Node id 127 is
the highest CANopen node id: no drive at its default id (1) and no flexlink or gauge id
(0x680..0x6FF) collides with 0x77F; a drive configured to node id 127 is refused.

Running: the link sends SYNC with the CiA 301 counter (1..240) every ``period_s`` of ``now_s``
(``lockstep``: as soon as the torque answering the previous SYNC is out, or
``LOCKSTEP_SYNC_TIMEOUT_S`` after it when none came). The TPDO1 answering SYNC c (the oldest SYNC
not yet answered: an answer may come after the next SYNC went out) is one feedback sample (hub
encoder counts = round(position actual / N), trigger count = c); TPDO2 gives the hub rate; the
gauge node answers the same SYNC with GaugeFrame ``sync_counter`` = c. The answer is one
RPDO1: controlword 0x0F and target torque ``round(drive torque / rated * 1000)`` ‰ (clamped).

Faults (while enabled): an EMCY with a non-zero error code, a statusword reporting FAULT, the
drive leaving OPERATION ENABLED after reaching it, a heartbeat reporting an NMT state other
than OPERATIONAL, no heartbeat for ``heartbeat_timeout_s``.

Disable from OPERATION ENABLED is a controlled stop: with a braking 0x605A (1..8) the drive's own
quick stop (RPDO1 controlword 0x02, target torque 0: the drive brakes on its encoder with 0x6085 or
its limits, QUICK STOP ACTIVE, then SWITCH ON DISABLED by itself for 1..4); without one (0, or not
supported) the master brakes on the drive's velocity actual: hub torque
``-BRAKE_FRACTION * limit * clamp(rate / BRAKE_RATE_RAD_S, -1, 1)`` (collocated rate feedback:
passive, whatever the beam). The quick stop of 0x605A 1..4 ends when the drive is SWITCH ON
DISABLED (it judges its standstill), of 5..8 at standstill (|hub rate| < ``STANDSTILL_RAD_S`` for
``STANDSTILL_SAMPLES`` SYNCs), either after ``QUICK_STOP_TIMEOUT_S`` at the latest; the brake at
standstill or after ``STOP_TIMEOUT_S``: RPDO1 disable
voltage 0x00 after a quick stop, else shutdown 0x06, target torque 0 (``stopped``). Before OPERATION
ENABLED disable is that last RPDO1 at once. ``release_frames`` leaves the drive ready for the next
master before this one goes silent: SYNC stops, 0x1016:1 = 0 (the consumer heartbeat disarmed, so
the master's silence faults nothing), then NMT pre-operational (``released``). The strain comes from
the gauge node (``hil.nodes.drives.gauge_node``).
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import can

from hil.can.id_plan import DEFAULT_MASTER_NODE_ID
from hil.nodes.drives import cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.base import FRESH, NOTHING, Gear, LinkEvent
from hil.nodes.drives.gauge_node import DriveSample, GaugedDriveLink

HEARTBEAT_PRODUCER_MS = 100
CONSUMER_HEARTBEAT_MS = 300
"""The consumer heartbeat time the master arms in the drive's 0x1016:1 for itself [ms] (3 of its periods)."""
FAULT_RESETS_MAX = 2
STOP_TIMEOUT_S = 1.0
"""The longest controlled stop of the master's brake before the drive is disabled anyway [s]."""
QUICK_STOP_TIMEOUT_S = 3.0
"""The longest the drive's own quick stop may take before the master disables it anyway [s]."""
STANDSTILL_RAD_S = 0.02
"""Hub rate [rad/s] below which the hub counts as standing still."""
STANDSTILL_SAMPLES = 3
BRAKE_FRACTION = 1.0
"""The master's brake torque as a fraction of the torque limit (no quick stop of the drive's own)."""
BRAKE_RATE_RAD_S = 0.5
"""Hub rate [rad/s] from which the master brakes with the full ``BRAKE_FRACTION``."""
CW_QUICK_STOP = 0x02
"""Controlword quick stop (enable voltage, quick stop bit 2 cleared)."""
QUICK_STOP_BRAKING = range(1, 9)
"""0x605A option codes with which the drive brakes on a quick stop (0: it coasts; < 0: manufacturer's)."""
HEARTBEAT_TIMEOUT_S = 0.35
"""Heartbeat consumer time: 3.5 producer periods."""
MASTER_HEARTBEAT_PERIOD_S = 0.1
"""The master's own heartbeat producer period [s] (what the drive's 0x1016 entry watches)."""
SDO_TIMEOUT_S = 0.5
SDO_ABORT_DEVICE_STATE = 0x0800_0022
"""SDO abort "data cannot be transferred because of the present device state" (e.g. a fault reaction runs)."""
SDO_RETRY_S = 0.05
SDO_RETRIES_MAX = 40
"""A request aborted for the device state is sent again every ``SDO_RETRY_S``, up to this many times (2 s)."""
LOCKSTEP_SYNC_TIMEOUT_S = 0.5
OUTSTANDING_SYNCS_MAX = 4
"""SYNCs whose TPDO1 has not come yet beyond which the oldest are taken as lost (their TPDO1 never comes)."""
STATE_STEPS_MAX = 8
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
    on_read: Callable[[bytes | None], None] | None = None
    start_after: bool = False
    """NMT start once this write is answered (the end of the configuration)."""
    optional: bool = False
    """An abort is no fault: ``on_read`` gets None (an object the drive may not have)."""
    then_release: bool = False
    """NMT pre-operational once this write is answered: the drive released."""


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
                 master_node_id: int = DEFAULT_MASTER_NODE_ID, gear: Gear = Gear(),
                 keep_drive_limits: bool = False) -> None:
        """``torque_limit_nm``: the controller's command limit [N*m]; ``keep_drive_limits``: read 0x6072, never
        write it (module docstring)."""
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
        self.gear = gear
        self.keep_drive_limits = keep_drive_limits
        self.drive_max_permille: int | None = None
        """The drive's own max torque 0x6072 [‰] (read with ``keep_drive_limits``)."""
        self.quick_stop_option: int | None = None
        self.quick_stop_deceleration: int | None = None
        self.hub_rate_rad_s = 0.0
        """The hub rate of the last TPDO2 (velocity actual / N) [rad/s]."""
        self.refusal: str | None = None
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
        self._outstanding: deque[int] = deque()
        """The counters of the SYNCs sent whose TPDO1 has not arrived, oldest first."""
        self._next_sync_s: float | None = None
        self._cycle_done = True
        self._last_heartbeat_s: float | None = None
        self._next_master_heartbeat_s: float | None = None
        self._sampling = False
        self._syncing = False
        self._encoder_increments = 0
        self._fault_resets = 0
        self._sdo_retries = 0
        self._sdo_retry_s: float | None = None
        self._stop: str | None = None
        """The running controlled stop: "quick stop" (the drive's) or "brake" (the master's); None: none."""
        self._stop_start_s = 0.0
        self._still = 0
        self._stop_detail: str | None = None
        self._released = True
        self._release_began = False

    # -- frames in ------------------------------------------------------------------------
    def owns_drive(self, frame: can.Message) -> bool:
        """EMCY, TPDO1/2, SDO answers and the heartbeat of this drive's node id."""
        return not frame.is_extended_id and frame.arbitration_id in self._ids

    def drive_filters(self) -> list[dict[str, int | bool]]:
        """One exact filter per id ``owns_drive`` accepts."""
        return [{"can_id": can_id, "can_mask": 0x7FF, "extended": False} for can_id in sorted(self._ids)]

    def on_frame(self, frame: can.Message, now_s: float) -> LinkEvent:
        """As ``GaugedDriveLink``; a GaugeFrame before the samples start (SYNCs of the configuration, another
        master's or a pre-flight check's) is checked by the node's decoder and dropped: no partner, not unpaired.
        While the enable configures the drive (no torque yet), each of its frames is a sign of life (``FRESH``):
        the controller's sensor timeout counts from the last one, so a drive that makes the master wait (a fault
        reaction of its own, SDO retries) does not trip it."""
        if self.owns_drive(frame):
            event = super().on_frame(frame, now_s)
            configuring = self._enabled and not self._sampling and self._fault is None
            return FRESH if event == NOTHING and configuring else event
        if self._sampling:
            return super().on_frame(frame, now_s)
        self._decoder.decode(frame, now_s)
        return NOTHING

    def on_drive_frame(self, frame: can.Message, now_s: float) -> DriveSample | None:
        """TPDO1 -> a ``DriveSample`` once OPERATION ENABLED was reached; the rest updates state/faults."""
        if frame.is_remote_frame or frame.is_error_frame:
            return None
        base = frame.arbitration_id - self.node_id
        data = bytes(frame.data)
        if base == cia301.TPDO1_BASE and len(data) >= 6:
            return self._on_tpdo1(*struct.unpack_from("<Hi", data), now_s)
        if base == cia301.TPDO2_BASE and len(data) >= 4:
            self._on_velocity(struct.unpack_from("<i", data)[0])
        elif base == cia301.SDO_TX_BASE:
            self._on_sdo(frame, now_s)
        elif base == cia301.HEARTBEAT_BASE and data:
            self._on_heartbeat(data[0], now_s)
        elif base == cia301.EMCY_BASE and len(data) >= 3:
            code, register = struct.unpack_from("<HB", data)
            self.emcy_codes.append(code)
            if code and self._enabled and self._reached_operation:
                self._set_fault(f"EMCY 0x{code:04X} (error register 0x{register:02X})")
        return None

    def _on_velocity(self, increments_s: int) -> None:
        self.hub_rate_rad_s = self.gear.hub_of_motor(increments_s / self.counts_per_rev * 2.0 * math.pi)
        if self._stop is not None:
            self._still = self._still + 1 if abs(self.hub_rate_rad_s) < STANDSTILL_RAD_S else 0
        if self._stop == "brake":  # out with the next poll, whether or not the gauge node answers
            self._outbox.append(self._rpdo1(self._brake_permille(), 0.0))

    def _on_tpdo1(self, word: int, position: int, now_s: float) -> DriveSample | None:
        # the TPDO1 answers the oldest SYNC not yet answered (one per SYNC, in order), which is not always the last
        # one sent: a late answer arrives after the next SYNC went out
        trigger = self._outstanding.popleft() if self._outstanding else self._sync_counter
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
        return DriveSample(round(self.gear.hub_of_motor(position)), trigger)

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
        if response.abort_code == SDO_ABORT_DEVICE_STATE and self._sdo_retries < SDO_RETRIES_MAX:
            self._sdo_retries += 1  # the drive is busy (a stop reaction of its own): ask again shortly
            self._script.insert(0, pending)
            self._sdo_retry_s = now_s + SDO_RETRY_S
            return
        self._sdo_retries = 0
        if response.abort_code and not pending.optional:
            self._set_fault(f"SDO abort 0x{response.abort_code:08X} at {where}")
            return
        if pending.on_read is not None:
            pending.on_read(None if response.abort_code else response.data)
        if pending.start_after:
            self._outbox.append(cia301.nmt(cia301.NMT_START, self.node_id, now_s))
            self._syncing = True
        if pending.then_release:
            self._outbox.append(cia301.nmt(cia301.NMT_PRE_OPERATIONAL, self.node_id, now_s))
            self._released = True
        if self._fault is None or not self._released:
            self._next_sdo(now_s)

    def _set_fault(self, reason: str) -> None:
        if self._fault is None:
            self._fault = reason
        if self._released:
            self._script, self._sdo_pending = [], None

    # -- enable / disable -----------------------------------------------------------------
    def enable_frames(self, now_s: float) -> list[can.Message]:
        """NMT pre-operational and the first SDO of the enable script (module docstring)."""
        self._enabled, self._running, self._reached_operation, self._sampling = True, False, False, False
        self._fault, self._state_steps, self._fault_resets, self.refusal = None, 0, 0, None
        self._stop, self._release_began = None, False
        self._outstanding.clear()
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
            _Sdo(0x1016, 1, _u32(self.master_node_id << 16 | CONSUMER_HEARTBEAT_MS)),
            _Sdo(0x6060, 0, struct.pack("<b", states.MODE_CYCLIC_SYNCHRONOUS_TORQUE)),
            _Sdo(0x6076, 0, on_read=self._on_rated_torque),
            *([_Sdo(0x6072, 0, on_read=self._on_max_torque)] if self.keep_drive_limits else []),
            _Sdo(0x605A, 0, on_read=self._on_quick_stop_option, optional=True),
            _Sdo(0x6085, 0, on_read=self._on_quick_stop_deceleration, optional=True),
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
        self.max_torque_permille = min(0xFFFF, round(self.gear.drive_torque_nm(self.torque_limit_nm)
                                                     / self.rated_torque_nm * PERMILLE))
        if not self.keep_drive_limits:
            self._script.insert(0, _Sdo(0x6072, 0, _u16(self.max_torque_permille)))

    def _on_max_torque(self, data: bytes) -> None:
        """The drive's own 0x6072: a refusal when it is below the controller's limit, else the clamp."""
        self.drive_max_permille = int.from_bytes(data, "little")
        drive_nm = torque_nm_of_permille(self.drive_max_permille, self.rated_torque_nm)
        hub_drive_nm = self.gear.hub_torque_nm(drive_nm)
        hub_controller_nm = self.gear.hub_torque_nm(self.gear.drive_torque_nm(self.torque_limit_nm))
        if hub_controller_nm > hub_drive_nm * (1 + 1e-9):
            self.refusal = (f"the controller's torque limit {hub_controller_nm:g} N*m at the hub is above the drive's "
                            f"{hub_drive_nm:g} N*m (max torque 0x6072 {self.drive_max_permille} ‰ of rated 0x6076 "
                            f"{self.rated_torque_nm:g} N*m, gear ratio {self.gear.ratio:g}); lower --torque-limit-nm "
                            "(the drive's own limit is never raised)")
            self._set_fault(self.refusal)
            return
        self.max_torque_permille = min(self.max_torque_permille, self.drive_max_permille)

    def _on_quick_stop_option(self, data: bytes | None) -> None:
        self.quick_stop_option = None if data is None else int.from_bytes(data[:2], "little", signed=True)

    def _on_quick_stop_deceleration(self, data: bytes | None) -> None:
        self.quick_stop_deceleration = None if data is None else int.from_bytes(data, "little")

    def _on_encoder_increments(self, data: bytes) -> None:
        self._encoder_increments = int.from_bytes(data, "little")

    def _on_motor_revolutions(self, data: bytes) -> None:
        revolutions = int.from_bytes(data, "little")
        if revolutions == 0 or self._encoder_increments != self.counts_per_rev * revolutions:
            self._set_fault(f"position encoder resolution 0x608F = {self._encoder_increments} increments / "
                            f"{revolutions} rev; the controller needs {self.counts_per_rev} increments/rev")

    def _on_statusword(self, data: bytes) -> None:
        self._syncing = False  # paused during the walk: the first sample in OPERATION ENABLED is the controller's
        word = int.from_bytes(data, "little")
        self.statusword = word
        state = states.state_of(word)
        if state == states.OPERATION_ENABLED:
            self._controlword = states.CW_ENABLE_OPERATION
            self._running, self._reached_operation, self._cycle_done = True, True, True
            return
        if state == states.FAULT:
            if self._fault_resets >= FAULT_RESETS_MAX:
                self._script += [_Sdo(0x603F, 0, on_read=self._on_persisting_fault, optional=True)]
                return
            self._fault_resets += 1
            self._script += [_Sdo(0x6040, 0, _u16(0)), _Sdo(0x6040, 0, _u16(states.CW_FAULT_RESET)),
                             _Sdo(0x6041, 0, on_read=self._on_statusword)]
            return
        command = states.command_towards_operation(state)
        self._state_steps += 1
        if command is None or self._state_steps > STATE_STEPS_MAX:
            self._set_fault(f"CiA 402 state machine stuck in {state or f'statusword 0x{word:04X}'}")
            return
        self._script += [_Sdo(0x6040, 0, _u16(command)), _Sdo(0x6041, 0, on_read=self._on_statusword)]

    def _on_persisting_fault(self, data: bytes | None) -> None:
        code = "not readable" if data is None else f"0x{int.from_bytes(data[:2], 'little'):04X}"
        emcy = ", ".join(f"0x{c:04X}" for c in self.emcy_codes if c) or "none"
        self._set_fault(f"drive FAULT persists after {FAULT_RESETS_MAX} fault resets (0x6040 bit 7): error code "
                        f"0x603F {code}, EMCY {emcy}: remove its cause (or power-cycle the drive)")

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
        """The controlled stop from OPERATION ENABLED (module docstring), else RPDO1 shutdown (0x06), zero torque."""
        if self._stop is not None:
            return []
        operating = self._enabled and self._running and self._fault is None and self.rated_torque_nm is not None
        self._enabled = False
        self._script, self._sdo_pending = [], None
        if not operating:
            self._controlword = states.CW_SHUTDOWN
            return [self._rpdo1(0, now_s)]
        quick = self.quick_stop_option in QUICK_STOP_BRAKING
        self._stop = "quick stop" if quick else "brake"
        self._stop_start_s, self._still, self._stop_detail = now_s, 0, None
        if quick:
            self._controlword = CW_QUICK_STOP
        return [self._rpdo1(0, now_s)]

    def _brake_permille(self) -> int:
        """The master's brake (module docstring) as target torque [‰]."""
        hub_nm = -BRAKE_FRACTION * self.gear.hub_torque_nm(self.gear.drive_torque_nm(self.torque_limit_nm)) * max(
            -1.0, min(1.0, self.hub_rate_rad_s / BRAKE_RATE_RAD_S))
        return torque_permille(hub_nm / self.gear.ratio, self.rated_torque_nm, self.max_torque_permille)

    def _stop_end(self, now_s: float) -> list[can.Message]:
        """The end of the controlled stop when due: the last RPDO1 (after a quick stop disable voltage, else shutdown)."""
        elapsed_s = now_s - self._stop_start_s
        state = states.state_of(self.statusword or 0)
        drive_decides = self._stop == "quick stop" and self.quick_stop_option in range(1, 5)  # it leaves by itself
        timeout_s = QUICK_STOP_TIMEOUT_S if self._stop == "quick stop" else STOP_TIMEOUT_S
        if self._still >= STANDSTILL_SAMPLES and not drive_decides:
            self._stop_detail = (f"{self._stop}: standstill (|hub rate| < {STANDSTILL_RAD_S:g} rad/s) after "
                                 f"{elapsed_s:.3f} s")
        elif self._stop == "quick stop" and state == states.SWITCH_ON_DISABLED:
            self._stop_detail = f"quick stop: the drive ended it (SWITCH ON DISABLED) after {elapsed_s:.3f} s"
        elif state == states.FAULT or elapsed_s >= timeout_s:
            self._stop_detail = (f"{self._stop}: no standstill within {elapsed_s:.3f} s (hub rate "
                                 f"{self.hub_rate_rad_s:.3f} rad/s, {state}), disabled")
        else:
            return []
        self._controlword = states.CW_DISABLE_VOLTAGE if self._stop == "quick stop" else states.CW_SHUTDOWN
        self._stop = None
        return [self._rpdo1(0, now_s)]

    def release_frames(self, now_s: float) -> list[can.Message]:
        """SYNC off, the consumer heartbeat 0x1016:1 disarmed, then NMT pre-operational (module docstring)."""
        self._running = self._syncing = False
        self._release_began = True
        self._outstanding.clear()
        if self.nmt_state is None:
            return []
        self._released = False
        self._script = [_Sdo(0x1016, 1, _u32(0), then_release=True, optional=True)]
        self._sdo_pending = None
        self._next_sdo(now_s)
        return self._take_outbox()

    @property
    def released(self) -> bool:
        """True once the release exchange is done (or none began)."""
        return self._released

    @property
    def stopped(self) -> bool:
        """False while the controlled stop runs."""
        return self._stop is None

    @property
    def stop_detail(self) -> str | None:
        """How the last controlled stop ended."""
        return self._stop_detail

    # -- frames out -----------------------------------------------------------------------
    def torque_frames(self, torque_nm: float, now_s: float) -> list[can.Message]:
        """One RPDO1 (the current controlword; the torque only while enabled); ends the SYNC cycle."""
        self._cycle_done = True
        if self._stop == "brake" or self._release_began:  # the brake's RPDO1s go with TPDO2; released: none
            return []
        if not (self._enabled and self._running) or self.rated_torque_nm is None:
            return [self._rpdo1(0, now_s)]
        drive_nm = self.gear.drive_torque_nm(torque_nm)
        return [self._rpdo1(torque_permille(drive_nm, self.rated_torque_nm, self.max_torque_permille), now_s)]

    def _rpdo1(self, permille: int, now_s: float) -> can.Message:
        return cia301.frame(cia301.RPDO1_BASE + self.node_id, struct.pack("<Hh", self._controlword, permille), now_s)

    def poll(self, now_s: float) -> list[can.Message]:
        """The next SDO of the enable script, SYNC and the master's heartbeat when due, the heartbeat
        consumer and SDO timeouts; ``now_s`` [s, wall clock in both timings]."""
        if self._sdo_pending is not None and now_s - self._sdo_sent_s > SDO_TIMEOUT_S:
            pending = self._sdo_pending
            self._released = True
            self._set_fault(f"no SDO answer for 0x{pending.index:04X}:{pending.subindex:02X} within {SDO_TIMEOUT_S} s")
        if (self._enabled and self._last_heartbeat_s is not None
                and now_s - self._last_heartbeat_s > self.heartbeat_timeout_s):
            self._set_fault(f"heartbeat lost (none for {self.heartbeat_timeout_s} s)")
        if self._sdo_retry_s is not None and now_s >= self._sdo_retry_s:
            self._sdo_retry_s = None
            self._next_sdo(now_s)
        frames = self._take_outbox(now_s)
        if self._stop is not None:
            frames += self._stop_end(now_s)
        if self._next_master_heartbeat_s is None or now_s >= self._next_master_heartbeat_s:
            self._next_master_heartbeat_s = now_s + MASTER_HEARTBEAT_PERIOD_S
            frames.append(cia301.heartbeat(self.master_node_id, cia301.STATE_OPERATIONAL, now_s))
        if (self._running or self._syncing) and self._sync_due(now_s):
            self._sync_counter = cia301.next_sync_counter(self._sync_counter)
            self.syncs_sent += 1
            self._cycle_done = False
            frames.append(cia301.sync(self._sync_counter, now_s))
            self._outstanding.append(self._sync_counter)
            while len(self._outstanding) > OUTSTANDING_SYNCS_MAX:
                self._outstanding.popleft()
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
        return self._next_sync_s if (self._running or self._syncing) and not self.lockstep else None

    def _take_outbox(self, now_s: float | None = None) -> list[can.Message]:
        frames, self._outbox = self._outbox, []
        if now_s is not None:
            for frame in frames:
                frame.timestamp = now_s
        return frames

    @property
    def heard(self) -> bool:
        """True once a heartbeat (or boot-up) of this node arrived."""
        return self.nmt_state is not None

    @property
    def fault(self) -> str | None:
        """The fault seen since the last enable."""
        return self._fault
