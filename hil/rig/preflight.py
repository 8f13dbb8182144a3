"""``flexlink deploy check``: the pre-flight checklist of a drive before a deploy run. It listens,
asks the drive what it can without changing its state, and never enables torque. Both profiles
share ``CheckItem``, the gauge line (``gauge_item``) and the ids line (``ids_item``); each line
passes or fails with a detail text, and the CLI prints them alike (``format_checklist``).

``odrive`` (``listen_odrive`` + ``odrive_checklist``; it sends nothing but one Get_Version RTR):

1. *drive found*: an ODrive Heartbeat of ``node_id`` within the listening window;
2. *no axis error* and *axis idle*: Axis_Error 0 and Axis_State IDLE (a deploy run enables it itself);
3. *firmware 0.6.x*: the Get_Version answer (the CANSimple layout this profile speaks);
4. *feedback at the period*: median interval of Get_Encoder_Estimates within 10 % of the control period;
5. *heartbeat <= 200 ms*: median Heartbeat interval (the controller's drive-fault latency);
6. *gauge node present*: GaugeFrame of the arm with a valid E2E CRC/counter, and its ``sync_counter``
   advancing one per estimates frame (the pairing rule of ``hil.nodes.drives.base``);
7. *torque limit*: the drive's torque limit, which CANSimple cannot read back, as stated with
   ``--drive-torque-limit-nm``, must not exceed the controller's; not stated = fail;
8. *watchdog*: the drive's watchdog timeout as stated with ``--drive-watchdog-s`` must lie in
   (2 periods, 0.5 s]; not stated = fail;
9. *flexlink ids free*: no frame on the ids the arm's controller sends (another controller on this arm).

``cia402`` (``listen_cia402`` + ``cia402_checklist``): it sends only expedited SDO *upload*
requests (reads, 0x600 + n, one at a time, each answered or given up after
``hil.nodes.drives.cia402.SDO_TIMEOUT_S``) and SYNC (0x080 with the CiA 301 counter, every control
period of the listening window, for the gauge node). No NMT command, no SDO download, no RPDO:
the drive's NMT and CiA 402 states stay as they are (a PRE-OPERATIONAL drive ignores SYNC; an
OPERATIONAL one answers it with its synchronous TPDOs, which are reads too). Lines:

1. *drive found*: a heartbeat or boot-up (0x700 + n) of node n within the listening window;
2. *identity 0x1018*: vendor id, product code and revision number read back (printed);
3. *device type 0x1000 = 402*: the low 16 bits of 0x1000 are the device profile 402;
4. *NMT state*: the last heartbeat reports PRE-OPERATIONAL or OPERATIONAL (the master takes it
   from there; boot-up only means no heartbeat producer, STOPPED answers no SDO);
5. *statusword 0x6041*: neither FAULT nor OPERATION ENABLED (a deploy run enables it itself);
6. *cyclic synchronous torque (0x6502 bit 9)*: supported drive modes include mode 10;
7. *max torque 0x6072*: 0x6072 [‰] of the motor rated torque 0x6076 [mN*m] is at most the
   controller's torque limit [N*m] (a deploy run writes the controller's limit itself);
8. *heartbeat producer 0x1017*: 0 < 0x1017 <= 200 ms (the master's drive-fault latency);
9. *consumer heartbeat 0x1016*: an entry for the master's node id
   (``hil.can.id_plan.DEFAULT_MASTER_NODE_ID``) with a time in [2, 5] master heartbeat periods
   (``MASTER_HEARTBEAT_PERIOD_S``): the drive's fault reaction when the master's heartbeat stops;
10. *TPDO1 feedback mapping*: 0x1800:1 COB-ID 0x180 + n (valid), 0x1800:2 transmission type and
    0x1A00 mapping as the master configures them (``TPDO1_TRANSMISSION_TYPE``, ``TPDO1_MAPPING``):
    the check does not start the drive's PDOs, so the TPDO rate at the period cannot be measured;
    it is the mapping read back that is checked;
11. *encoder resolution 0x608F*: increments / motor revolutions = the controller's counts/rev;
12. *gauge node present*: as odrive, with the SYNCs this check sent as the triggers (its
    ``sync_counter`` follows the SYNC counter, one GaugeFrame per SYNC);
13. *flexlink ids free*: as odrive, plus the master's heartbeat id (another CANopen master).
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np

from hil.can.contract import SYNC_COUNTER_MODULUS as COUNTER_MODULUS
from hil.can.id_plan import DEFAULT_MASTER_NODE_ID
from hil.can.protocol import Decoder, database, frame_id
from hil.nodes.drives import cansimple, cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.cia402 import (
    MASTER_HEARTBEAT_PERIOD_S,
    SDO_TIMEOUT_S,
    TPDO1_MAPPING,
    TPDO1_TRANSMISSION_TYPE,
)

FEEDBACK_TOLERANCE = 0.10
HEARTBEAT_MAX_S = 0.2
WATCHDOG_MAX_S = 0.5
SUPPORTED_FIRMWARE = (0, 6)
CIA402_PROFILE = 402
CST_MODE_BIT = 9
"""Bit of supported drive modes 0x6502 for cyclic synchronous torque (mode 10)."""
CONSUMER_PERIODS_MIN, CONSUMER_PERIODS_MAX = 2, 5
"""Allowed consumer heartbeat time 0x1016 of the master, in master heartbeat periods."""
SDO_MISSES_MAX = 2
"""Unanswered SDO reads in a row after which the remaining reads are given up (no drive)."""
READ_EXTRA_S = 5.0
"""How long the SDO reads may go on after the listening window [s]."""
CIA402_READS = ((0x1000, 0), (0x1018, 1), (0x1018, 2), (0x1018, 3), (0x6041, 0), (0x6502, 0), (0x6072, 0),
                (0x6076, 0), (0x1017, 0), (0x1016, 0), (0x608F, 1), (0x608F, 2), (0x1800, 1), (0x1800, 2),
                (0x1A00, 0), *((0x1A00, sub) for sub in range(1, len(TPDO1_MAPPING) + 1)))
"""The objects the cia402 check reads (index, subindex); 0x1016's entries 1..0x1016:0 are added when read."""


@dataclass(frozen=True)
class CheckItem:
    """One checklist line."""

    name: str
    passed: bool
    detail: str


@dataclass
class _Heard:
    heartbeats: list[tuple[float, int, int]]
    estimates: list[float]
    gauges: list[int]
    version: tuple[int, ...] | None
    foreign_flexlink: int


def controller_ids(arm_node_id: int) -> frozenset[int]:
    """The ids the flexlink controller of arm ``arm_node_id`` sends (DBC sender Controller)."""
    return frozenset(frame_id(m.name, arm_node_id) for m in database().messages if "Controller" in m.senders)


def listen_odrive(bus: can.BusABC, odrive_node_id: int, arm_node_id: int, listen_s: float) -> _Heard:
    """Receive for ``listen_s`` (one Get_Version RTR sent at the start); what the drive and gauge said."""
    heard = _Heard([], [], [], None, 0)
    gauges = Decoder(arm_node_id, ["GaugeFrame"])
    ours = controller_ids(arm_node_id)
    bus.send(cansimple.version_request(odrive_node_id))
    deadline = time.monotonic() + listen_s
    while (left := deadline - time.monotonic()) > 0:
        frame = bus.recv(timeout=left)
        if frame is None:
            continue
        decoded = cansimple.decode(odrive_node_id, frame)
        if decoded is not None:
            _note(heard, decoded, frame.timestamp)  # the bus's receive time stamp, not this loop's
        elif (gauge := gauges.decode(frame)) is not None:
            heard.gauges.append(int(gauge.signals["sync_counter"]))
        elif frame.arbitration_id in ours and not frame.is_extended_id:
            heard.foreign_flexlink += 1
    return heard


def _note(heard: _Heard, decoded: cansimple.Decoded, now_s: float) -> None:
    if decoded.cmd == cansimple.CMD_HEARTBEAT:
        heard.heartbeats.append((now_s, int(decoded.values[0]), int(decoded.values[1])))
    elif decoded.cmd == cansimple.CMD_GET_ENCODER_ESTIMATES:
        heard.estimates.append(now_s)
    elif decoded.cmd == cansimple.CMD_GET_VERSION:
        heard.version = tuple(int(v) for v in decoded.values)


def odrive_checklist(heard: _Heard, period_s: float, controller_torque_limit_nm: float,
                     drive_torque_limit_nm: float | None, drive_watchdog_s: float | None) -> list[CheckItem]:
    """The checklist lines from what was heard and what the user stated (see the module docstring)."""
    items = [CheckItem("drive found", bool(heard.heartbeats), f"{len(heard.heartbeats)} heartbeats")]
    last = heard.heartbeats[-1] if heard.heartbeats else None
    items.append(CheckItem("no axis error", last is not None and last[1] == cansimple.AXIS_ERROR_NONE,
                           "no heartbeat" if last is None else f"Axis_Error 0x{last[1]:08X}"))
    items.append(CheckItem("axis idle (torque off)", last is not None and last[2] == cansimple.AXIS_STATE_IDLE,
                           "no heartbeat" if last is None else f"Axis_State {last[2]}"))
    fw = None if heard.version is None else heard.version[4:7]
    items.append(CheckItem("firmware 0.6.x", fw is not None and fw[:2] == SUPPORTED_FIRMWARE,
                           "no Get_Version answer" if fw is None else "firmware {}.{}.{}".format(*fw)))
    items.append(_rate_item("feedback at the period", heard.estimates, period_s, FEEDBACK_TOLERANCE))
    beats = [t for t, _, _ in heard.heartbeats]
    median = float(np.median(np.diff(beats))) if len(beats) > 1 else None
    items.append(CheckItem(f"heartbeat <= {HEARTBEAT_MAX_S * 1e3:.0f} ms", median is not None and median <= HEARTBEAT_MAX_S,
                           "fewer than 2 heartbeats" if median is None else f"median {median * 1e3:.1f} ms"))
    items.append(gauge_item(heard.gauges, len(heard.estimates), "estimates frames",
                            lambda c: (c + 1) % COUNTER_MODULUS))
    items.append(CheckItem("torque limit", drive_torque_limit_nm is not None
                           and 0 < drive_torque_limit_nm <= controller_torque_limit_nm,
                           "not stated (--drive-torque-limit-nm; CANSimple cannot read it back)"
                           if drive_torque_limit_nm is None else
                           f"drive {drive_torque_limit_nm:g} N*m, controller {controller_torque_limit_nm:g} N*m"))
    items.append(CheckItem("watchdog", drive_watchdog_s is not None and 2 * period_s < drive_watchdog_s <= WATCHDOG_MAX_S,
                           "not stated (--drive-watchdog-s)" if drive_watchdog_s is None else
                           f"{drive_watchdog_s:g} s; allowed {2 * period_s:g} < watchdog <= {WATCHDOG_MAX_S:g} s"))
    items.append(ids_item(heard.foreign_flexlink, "this arm's controller ids"))
    return items


def _rate_item(name: str, times: list[float], period_s: float, tolerance: float) -> CheckItem:
    if len(times) < 3:
        return CheckItem(name, False, f"{len(times)} frames")
    median = float(np.median(np.diff(times)))
    ok = abs(median - period_s) <= tolerance * period_s
    return CheckItem(name, ok, f"median {median * 1e3:.2f} ms, period {period_s * 1e3:g} ms")


def gauge_item(counters: list[int], triggers: list[int] | int, trigger_name: str,
               next_counter: Callable[[int], int]) -> CheckItem:
    """*gauge node present*: at least 3 valid GaugeFrames whose ``sync_counter`` s follow
    ``next_counter``, one frame per trigger (their count within one of the triggers'). ``triggers``:
    the trigger counters when known (cia402: the SYNCs sent; the ``sync_counter`` s must then be a run
    of them), else only how many triggers there were (odrive: the estimates frames)."""
    count = triggers if isinstance(triggers, int) else len(triggers)
    if len(counters) < 3:
        return CheckItem("gauge node present", False, f"{len(counters)} valid GaugeFrames")
    jumps = sorted({(b - a) % COUNTER_MODULUS for a, b in zip(counters, counters[1:]) if b != next_counter(a)})
    detail = f"{len(counters)} GaugeFrames for {count} {trigger_name}, sync_counter "
    if jumps:
        return CheckItem("gauge node present", False, detail + f"jumps {jumps}")
    if not isinstance(triggers, int) and not _is_run_of(counters, triggers):
        return CheckItem("gauge node present", False, detail + f"{counters[0]}.. is not the counter of the "
                         f"{trigger_name} ({triggers[0]}..)")
    return CheckItem("gauge node present", abs(len(counters) - count) <= 1, detail + "advances one per frame")


def _is_run_of(counters: list[int], triggers: list[int]) -> bool:
    """True when ``counters`` equal consecutive entries of ``triggers``."""
    return any(triggers[i:i + len(counters)] == counters for i, c in enumerate(triggers) if c == counters[0])


def ids_item(foreign_frames: int, whose: str) -> CheckItem:
    """*flexlink ids free*: no frame of another node on ``whose`` ids."""
    return CheckItem("flexlink ids free", foreign_frames == 0, f"{foreign_frames} frames on {whose} from another node")


def format_checklist(items: list[CheckItem]) -> list[str]:
    """One ``[PASS]``/``[FAIL]`` line per item, as ``deploy check`` prints them."""
    return [f"  [{'PASS' if item.passed else 'FAIL'}] {item.name}: {item.detail}" for item in items]


@dataclass
class CiA402Heard:
    """What the cia402 check heard: the drive's heartbeats (receive time [s], NMT state), the objects
    read back ((index, subindex) -> bytes, an SDO abort code, or None: no answer), the counters of
    the SYNCs it sent and of the valid GaugeFrames, and frames of another node on the master's ids."""

    heartbeats: list[tuple[float, int]] = field(default_factory=list)
    objects: dict[tuple[int, int], bytes | int | None] = field(default_factory=dict)
    syncs: list[int] = field(default_factory=list)
    gauges: list[int] = field(default_factory=list)
    foreign_flexlink: int = 0


class _SdoReader:
    """The check's SDO client: one expedited upload at a time, ``SDO_TIMEOUT_S`` each."""

    def __init__(self, bus: can.BusABC, node_id: int, heard: CiA402Heard) -> None:
        self.bus, self.node_id, self.heard = bus, node_id, heard
        self.reads = list(CIA402_READS)
        self.pending: tuple[int, int] | None = None
        self.sent_s = 0.0
        self.misses = 0

    @property
    def done(self) -> bool:
        return self.pending is None and (not self.reads or self.misses >= SDO_MISSES_MAX)

    def poll(self, now_s: float) -> None:
        """Give up a read unanswered for ``SDO_TIMEOUT_S``; send the next one."""
        if self.pending is not None and now_s - self.sent_s > SDO_TIMEOUT_S:
            self.heard.objects[self.pending], self.pending = None, None
            self.misses += 1
        if self.pending is None and not self.done:
            self.pending, self.sent_s = self.reads.pop(0), now_s
            self.bus.send(cia301.sdo_upload(self.node_id, *self.pending))

    def on_answer(self, frame: can.Message) -> None:
        answer = cia301.decode_sdo_response(frame)
        if answer is None or self.pending != (answer.index, answer.subindex):
            return
        self.heard.objects[self.pending] = answer.abort_code or answer.data
        if self.pending == (0x1016, 0) and not answer.abort_code and answer.data:
            self.reads[:0] = [(0x1016, sub) for sub in range(1, min(answer.data[0], cia301.NODE_ID_MAX) + 1)]
        self.pending, self.misses = None, 0

    def give_up(self) -> None:
        for key in ([self.pending] if self.pending is not None else []) + self.reads:
            self.heard.objects[key] = None


def listen_cia402(bus: can.BusABC, drive_node_id: int, arm_node_id: int, period_s: float, listen_s: float,
                  master_node_id: int = DEFAULT_MASTER_NODE_ID) -> CiA402Heard:
    """Listen for ``listen_s`` [s], sending SYNC every ``period_s`` [s] and reading ``CIA402_READS`` by SDO
    (the reads may go on ``READ_EXTRA_S`` beyond the window); what the drive and the gauge node said."""
    heard = CiA402Heard()
    reader = _SdoReader(bus, drive_node_id, heard)
    gauges = Decoder(arm_node_id, ["GaugeFrame"])
    theirs = controller_ids(arm_node_id) | {cia301.HEARTBEAT_BASE + master_node_id}
    start_s = time.monotonic()
    window_end_s, reads_end_s = start_s + listen_s, start_s + listen_s + READ_EXTRA_S
    next_sync_s, counter = start_s, 0
    while True:
        now_s = time.monotonic()
        reader.poll(now_s)
        if now_s < window_end_s and now_s >= next_sync_s:
            counter = cia301.next_sync_counter(counter)
            bus.send(cia301.sync(counter))
            heard.syncs.append(counter)
            next_sync_s = max(next_sync_s + period_s, now_s)
        if now_s >= window_end_s and (reader.done or now_s >= reads_end_s):
            break
        frame = bus.recv(timeout=max(0.0, min(next_sync_s, window_end_s) - now_s) if now_s < window_end_s else 0.01)
        if frame is None or frame.is_extended_id or frame.is_error_frame:
            continue
        if frame.arbitration_id == cia301.HEARTBEAT_BASE + drive_node_id and frame.data:
            heard.heartbeats.append((frame.timestamp, frame.data[0]))
        elif frame.arbitration_id == cia301.SDO_TX_BASE + drive_node_id:
            reader.on_answer(frame)
        elif (gauge := gauges.decode(frame)) is not None:
            heard.gauges.append(int(gauge.signals["sync_counter"]))
        elif frame.arbitration_id in theirs:
            heard.foreign_flexlink += 1
    reader.give_up()
    return heard


def _read(heard: CiA402Heard, index: int, subindex: int, fmt: str) -> tuple[int | None, str]:
    """The value of ``index:subindex`` (None when unread) and, when None, why."""
    where = f"0x{index:04X}:{subindex:02X}"
    value = heard.objects.get((index, subindex))
    if value is None:
        return None, f"no SDO answer for {where}"
    if isinstance(value, int):
        return None, f"SDO abort 0x{value:08X} at {where}"
    size = struct.calcsize(fmt)
    if len(value) < size:
        return None, f"{where} answered {len(value)} bytes, expected {size}"
    return struct.unpack_from(fmt, value)[0], ""


def _reads(heard: CiA402Heard, *objects: tuple[int, int, str]) -> tuple[list[int] | None, str]:
    """Several values; None and the first reason when one is missing."""
    values = []
    for index, subindex, fmt in objects:
        value, why = _read(heard, index, subindex, fmt)
        if value is None:
            return None, why
        values.append(value)
    return values, ""


def cia402_checklist(heard: CiA402Heard, drive_node_id: int, period_s: float, controller_torque_limit_nm: float,
                     counts_per_rev: int, master_node_id: int = DEFAULT_MASTER_NODE_ID) -> list[CheckItem]:
    """The checklist lines from what was heard and read back (see the module docstring); ``period_s`` [s],
    ``controller_torque_limit_nm`` [N*m], ``counts_per_rev`` [increments/rev] are the controller's."""
    beats = heard.heartbeats
    items = [CheckItem("drive found", bool(beats), f"{len(beats)} heartbeats of node {drive_node_id} "
                       f"(0x{cia301.HEARTBEAT_BASE + drive_node_id:03X})")]
    identity, why = _reads(heard, (0x1018, 1, "<I"), (0x1018, 2, "<I"), (0x1018, 3, "<I"))
    items.append(CheckItem("identity 0x1018", identity is not None, why if identity is None else
                           "vendor id 0x{:08X}, product code 0x{:08X}, revision 0x{:08X}".format(*identity)))
    device, why = _read(heard, 0x1000, 0, "<I")
    items.append(CheckItem(f"device type 0x1000 = {CIA402_PROFILE}", device is not None and device & 0xFFFF == CIA402_PROFILE,
                           why or f"0x{device:08X}: profile {device & 0xFFFF}, additional information 0x{device >> 16:04X}"))
    state = beats[-1][1] if beats else None
    name = None if state is None else cia301.NMT_STATE_NAMES.get(state, f"0x{state:02X}")
    items.append(CheckItem("NMT state", state in (cia301.STATE_PRE_OPERATIONAL, cia301.STATE_OPERATIONAL),
                           "no heartbeat" if state is None else f"{name} (last of {len(beats)} heartbeats; allowed "
                           "PRE-OPERATIONAL or OPERATIONAL)"))
    word, why = _read(heard, 0x6041, 0, "<H")
    word_state = None if word is None else states.state_of(word)
    items.append(CheckItem("statusword 0x6041", word is not None and word_state not in (states.FAULT, states.OPERATION_ENABLED),
                           why or f"0x{word:04X}: {word_state or 'no state'} (allowed: not FAULT, not OPERATION ENABLED)"))
    modes, why = _read(heard, 0x6502, 0, "<I")
    items.append(CheckItem(f"cyclic synchronous torque (0x6502 bit {CST_MODE_BIT})",
                           modes is not None and bool(modes >> CST_MODE_BIT & 1), why or
                           f"0x{modes:08X}: mode {states.MODE_CYCLIC_SYNCHRONOUS_TORQUE} "
                           + ("supported" if modes >> CST_MODE_BIT & 1 else "not supported")))
    items.append(_max_torque_item(heard, controller_torque_limit_nm))
    producer_ms, why = _read(heard, 0x1017, 0, "<H")
    items.append(CheckItem("heartbeat producer 0x1017", producer_ms is not None and 0 < producer_ms <= HEARTBEAT_MAX_S * 1e3,
                           why or f"{producer_ms} ms; allowed 0 < 0x1017 <= {HEARTBEAT_MAX_S * 1e3:.0f} ms"))
    items.append(_consumer_item(heard, master_node_id))
    items.append(_tpdo1_item(heard, drive_node_id))
    resolution, why = _reads(heard, (0x608F, 1, "<I"), (0x608F, 2, "<I"))
    items.append(CheckItem("encoder resolution 0x608F", resolution is not None and resolution[1] > 0
                           and resolution[0] == counts_per_rev * resolution[1], why or
                           f"{resolution[0]} increments / {resolution[1]} rev; the controller needs {counts_per_rev} "
                           "increments/rev"))
    items.append(gauge_item(heard.gauges, heard.syncs, "SYNCs", cia301.next_sync_counter))
    items.append(ids_item(heard.foreign_flexlink, "this arm's controller ids and the master's heartbeat id"))
    return items


def _max_torque_item(heard: CiA402Heard, controller_torque_limit_nm: float) -> CheckItem:
    values, why = _reads(heard, (0x6072, 0, "<H"), (0x6076, 0, "<I"))
    if values is None:
        return CheckItem("max torque 0x6072", False, why)
    max_permille, rated_mnm = values
    max_nm = max_permille * rated_mnm / 1e6
    return CheckItem("max torque 0x6072", rated_mnm > 0 and max_nm <= controller_torque_limit_nm,
                     f"{max_permille} ‰ of {rated_mnm / 1e3:g} N*m rated (0x6076) = {max_nm:g} N*m; allowed <= the "
                     f"controller's {controller_torque_limit_nm:g} N*m")


def _consumer_item(heard: CiA402Heard, master_node_id: int) -> CheckItem:
    name = "consumer heartbeat 0x1016"
    count, why = _read(heard, 0x1016, 0, "<B")
    if count is None:
        return CheckItem(name, False, why)
    low_ms = CONSUMER_PERIODS_MIN * MASTER_HEARTBEAT_PERIOD_S * 1e3
    high_ms = CONSUMER_PERIODS_MAX * MASTER_HEARTBEAT_PERIOD_S * 1e3
    allowed = f"allowed an entry for master node {master_node_id} with {low_ms:.0f} <= time <= {high_ms:.0f} ms"
    times_ms = []
    for sub in range(1, count + 1):
        entry, why = _read(heard, 0x1016, sub, "<I")
        if entry is not None and (entry >> 16) & 0x7F == master_node_id:
            times_ms.append(entry & 0xFFFF)
    ok = any(low_ms <= t <= high_ms for t in times_ms)
    found = ", ".join(f"{t} ms" for t in times_ms) or "no entry"
    return CheckItem(name, ok, f"master node {master_node_id}: {found}" + ("" if ok else f"; {allowed}"))


def _tpdo1_item(heard: CiA402Heard, drive_node_id: int) -> CheckItem:
    name = "TPDO1 feedback mapping"
    values, why = _reads(heard, (0x1800, 1, "<I"), (0x1800, 2, "<B"), (0x1A00, 0, "<B"),
                         *((0x1A00, sub, "<I") for sub in range(1, len(TPDO1_MAPPING) + 1)))
    if values is None:
        return CheckItem(name, False, why)
    cob_id, trans_type, count, *mapping = values
    expected_cob = cia301.TPDO1_BASE + drive_node_id
    ok = (cob_id == expected_cob and trans_type == TPDO1_TRANSMISSION_TYPE and count == len(TPDO1_MAPPING)
          and tuple(mapping) == TPDO1_MAPPING)
    got = f"COB-ID 0x{cob_id:08X}, type {trans_type}, mapping {', '.join(f'0x{m:08X}' for m in mapping[:count])}"
    want = (f"COB-ID 0x{expected_cob:08X}, type {TPDO1_TRANSMISSION_TYPE}, "
            f"mapping {', '.join(f'0x{m:08X}' for m in TPDO1_MAPPING)}")
    return CheckItem(name, ok, got + (" as the master configures it" if ok else f"; the master configures {want}")
                     + " (read back: the check starts no PDOs, so their rate is not measured)")
