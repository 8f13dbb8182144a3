"""The ``cia402`` pre-flight check (``listen_cia402`` + ``cia402_checklist``): it sends only
expedited SDO *upload* requests (reads, 0x600 + n, one at a time, each answered or given up after
``hil.nodes.drives.cia402.SDO_TIMEOUT_S``) and SYNC (0x080 with the CiA 301 counter, every control
period of the listening window, for the gauge node). No NMT command, no SDO download, no RPDO:
the drive's NMT and CiA 402 states stay as they are (a PRE-OPERATIONAL drive ignores SYNC; an
OPERATIONAL one answers it with its synchronous TPDOs, which are reads too).

``ROWS``, one per line, name the objects each line judges (index, subindex, format); the check
reads exactly those, in row order, and a line whose object is not read back fails naming it:

1. *drive found*: a heartbeat or boot-up (0x700 + n) of node n within the listening window;
2. *identity 0x1018*: vendor id, product code and revision number read back (printed);
3. *device type 0x1000 = 402*: the low 16 bits of 0x1000 are the device profile 402;
4. *NMT state*: the last heartbeat reports PRE-OPERATIONAL or OPERATIONAL (the master takes it
   from there; boot-up only means no heartbeat producer, STOPPED answers no SDO);
5. *statusword 0x6041*: neither FAULT nor OPERATION ENABLED (a deploy run enables it itself);
6. *cyclic synchronous torque (0x6502 bit 9)*: supported drive modes include mode 10;
7. *max torque 0x6072*: 0x6072 [‰] of the motor rated torque 0x6076 [mN*m], times the gear ratio
   (at the hub), is at least the controller's torque limit at the hub [N*m] (a deploy run never
   raises the drive's limit; it refuses a controller limit above it);
8. *heartbeat producer 0x1017*: 0 < 0x1017 <= 200 ms (the master's drive-fault latency);
9. *consumer heartbeat 0x1016*: readable, and every entry for the master's node id
   (``hil.can.id_plan.DEFAULT_MASTER_NODE_ID``) with a time in [2, 5] master heartbeat periods
   (``MASTER_HEARTBEAT_PERIOD_S``); none is fine: a deploy run arms 0x1016:1 for the master itself
   (``hil.nodes.drives.cia402.CONSUMER_HEARTBEAT_MS``) and disarms it before it goes silent;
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
from dataclasses import dataclass, field, replace

import can

from hil.can.id_plan import DEFAULT_MASTER_NODE_ID
from hil.nodes.drives import cia301
from hil.nodes.drives import cia402_states as states
from hil.nodes.drives.cia402 import (
    CONSUMER_HEARTBEAT_MS,
    MASTER_HEARTBEAT_PERIOD_S,
    SDO_TIMEOUT_S,
    TPDO1_MAPPING,
    TPDO1_TRANSMISSION_TYPE,
)
from hil.rig.preflight.checklist import (
    GAUGE_LINE,
    HEARTBEAT_MAX_S,
    IDS_LINE,
    Bystanders,
    CheckItem,
    Heard,
    gauge_item,
    ids_item,
)

CIA402_PROFILE = 402
CST_MODE_BIT = 9
"""Bit of supported drive modes 0x6502 for cyclic synchronous torque (mode 10)."""
CONSUMER_PERIODS_MIN, CONSUMER_PERIODS_MAX = 2, 5
"""Allowed consumer heartbeat time 0x1016 of the master, in master heartbeat periods."""
CONSUMER_MS_MIN = CONSUMER_PERIODS_MIN * MASTER_HEARTBEAT_PERIOD_S * 1e3
CONSUMER_MS_MAX = CONSUMER_PERIODS_MAX * MASTER_HEARTBEAT_PERIOD_S * 1e3
"""The same bounds [ms]."""
SDO_MISSES_MAX = 2
"""Unanswered SDO reads in a row after which the remaining reads are given up (no drive)."""
READ_EXTRA_S = 5.0
"""How long the SDO reads may go on after the listening window [s]."""


@dataclass(frozen=True)
class SdoObject:
    """One object the check reads: index, subindex and its ``struct`` format; ``entries``: the format
    of the sub-indexes 1..n of an array whose sub-index 0 (this object) holds n (None: no array)."""

    index: int
    subindex: int
    fmt: str
    entries: str | None = None

    @property
    def key(self) -> tuple[int, int]:
        """(index, subindex), the key of ``CiA402Heard.objects``."""
        return self.index, self.subindex

    @property
    def label(self) -> str:
        """The index as the checklist names it (``0x6072``)."""
        return f"0x{self.index:04X}"

    @property
    def address(self) -> str:
        """Index and subindex (``0x6072:00``)."""
        return f"{self.label}:{self.subindex:02X}"

    def entry(self, subindex: int) -> SdoObject:
        """Entry ``subindex`` of the array this object counts (in the ``entries`` format)."""
        return SdoObject(self.index, subindex, self.entries or self.fmt)


def _subs(index: int, first: int, *formats: str) -> tuple[SdoObject, ...]:
    """The sub-indexes ``first``, ``first + 1``, ... of ``index``, one per format."""
    return tuple(SdoObject(index, first + i, fmt) for i, fmt in enumerate(formats))


@dataclass
class CiA402Heard(Heard):
    """What the cia402 check heard: the drive's heartbeats (receive time [s], NMT state), the objects
    read back ((index, subindex) -> bytes, an SDO abort code, or None: no answer) and the counters of
    the SYNCs it sent, besides the gauge node and the frames of another node on the master's ids."""

    heartbeats: list[tuple[float, int]] = field(default_factory=list)
    objects: dict[tuple[int, int], bytes | int | None] = field(default_factory=dict)
    syncs: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class Reading:
    """What one line is judged on: its objects and their values read back (in row order), everything
    heard, and the controller's side: torque limit at the hub [N*m], counts/rev [increments/rev], the master's
    node id, the gear ratio (motor revolutions per hub revolution)."""

    objects: tuple[SdoObject, ...]
    values: tuple[int, ...]
    heard: CiA402Heard
    drive_node_id: int
    controller_torque_limit_nm: float
    counts_per_rev: int
    master_node_id: int
    gear_ratio: float = 1.0


@dataclass(frozen=True)
class Row:
    """One checklist line: its name (``{0}``, ``{1}``, ...: the index of its objects), the objects it
    judges, its check and its detail (both given every object read back)."""

    name: str
    objects: tuple[SdoObject, ...]
    check: Callable[[Reading], bool]
    detail: Callable[[Reading], str]

    def item(self, reading: Reading) -> CheckItem:
        """The line: failed naming the first object not read back, else as ``check`` and ``detail`` say."""
        name = self.name.format(*(o.label for o in self.objects))
        values, why = _values(reading.heard, self.objects)
        if values is None:
            return CheckItem(name, False, why)
        reading = replace(reading, objects=self.objects, values=tuple(values))
        return CheckItem(name, self.check(reading), self.detail(reading))


def _read(heard: CiA402Heard, obj: SdoObject) -> tuple[int | None, str]:
    """The value of ``obj`` (None when unread) and, when None, why."""
    value = heard.objects.get(obj.key)
    if value is None:
        return None, f"no SDO answer for {obj.address}"
    if isinstance(value, int):
        return None, f"SDO abort 0x{value:08X} at {obj.address}"
    size = struct.calcsize(obj.fmt)
    if len(value) < size:
        return None, f"{obj.address} answered {len(value)} bytes, expected {size}"
    return struct.unpack_from(obj.fmt, value)[0], ""


def _values(heard: CiA402Heard, objects: tuple[SdoObject, ...]) -> tuple[list[int] | None, str]:
    """The values of ``objects``; None and the first reason when one is missing."""
    values = []
    for obj in objects:
        value, why = _read(heard, obj)
        if value is None:
            return None, why
        values.append(value)
    return values, ""


def _nmt_state(r: Reading) -> int | None:
    """The NMT state of the last heartbeat (None: none heard)."""
    return r.heard.heartbeats[-1][1] if r.heard.heartbeats else None


def _nmt_detail(r: Reading) -> str:
    state = _nmt_state(r)
    if state is None:
        return "no heartbeat"
    name = cia301.NMT_STATE_NAMES.get(state, f"0x{state:02X}")
    return f"{name} (last of {len(r.heard.heartbeats)} heartbeats; allowed PRE-OPERATIONAL or OPERATIONAL)"


def _cst_supported(r: Reading) -> bool:
    return bool(r.values[0] >> CST_MODE_BIT & 1)


def _max_torque_nm(r: Reading) -> float:
    """0x6072 [‰] of the rated torque 0x6076 [mN*m], in N*m."""
    max_permille, rated_mnm = r.values
    return max_permille * rated_mnm / 1e6


def _max_torque_ok(r: Reading) -> bool:
    return r.values[1] > 0 and r.controller_torque_limit_nm <= r.gear_ratio * _max_torque_nm(r) * (1 + 1e-9)


def _max_torque_detail(r: Reading) -> str:
    max_permille, rated_mnm = r.values
    return (f"{max_permille} ‰ of {rated_mnm / 1e3:g} N*m rated ({r.objects[1].label}) = {_max_torque_nm(r):g} N*m, "
            f"x gear ratio {r.gear_ratio:g} = {r.gear_ratio * _max_torque_nm(r):g} N*m at the hub; allowed >= the "
            f"controller's {r.controller_torque_limit_nm:g} N*m (the master never raises it)")


def _consumer_times_ms(r: Reading) -> list[int]:
    """The consumer heartbeat times [ms] of the entries read back for the master's node id."""
    counter = r.objects[0]
    times_ms = []
    for sub in range(1, r.values[0] + 1):
        entry, _ = _read(r.heard, counter.entry(sub))
        if entry is not None and (entry >> 16) & 0x7F == r.master_node_id:
            times_ms.append(entry & 0xFFFF)
    return times_ms


def _consumer_ok(r: Reading) -> bool:
    return all(CONSUMER_MS_MIN <= t <= CONSUMER_MS_MAX for t in _consumer_times_ms(r) if t)


def _consumer_detail(r: Reading) -> str:
    times_ms = [t for t in _consumer_times_ms(r) if t]
    if not times_ms:
        return (f"master node {r.master_node_id}: no entry (deploy run arms 0x1016:1 with {CONSUMER_HEARTBEAT_MS} ms "
                "itself and disarms it at its end)")
    allowed = (f"allowed entries for master node {r.master_node_id} with {CONSUMER_MS_MIN:.0f} <= time <= "
               f"{CONSUMER_MS_MAX:.0f} ms")
    return f"master node {r.master_node_id}: {', '.join(f'{t} ms' for t in times_ms)}" + (
        "" if _consumer_ok(r) else f"; {allowed}")


def _tpdo1_expected(r: Reading) -> tuple[int, ...]:
    """COB-ID, transmission type, mapping count and mapping entries as the master configures them."""
    return (cia301.TPDO1_BASE + r.drive_node_id, TPDO1_TRANSMISSION_TYPE, len(TPDO1_MAPPING), *TPDO1_MAPPING)


def _tpdo1_detail(r: Reading) -> str:
    cob_id, trans_type, count, *mapping = r.values
    got = f"COB-ID 0x{cob_id:08X}, type {trans_type}, mapping {', '.join(f'0x{m:08X}' for m in mapping[:count])}"
    want_cob, want_type, _, *want_mapping = _tpdo1_expected(r)
    want = f"COB-ID 0x{want_cob:08X}, type {want_type}, mapping {', '.join(f'0x{m:08X}' for m in want_mapping)}"
    ok = r.values == _tpdo1_expected(r)
    return (got + (" as the master configures it" if ok else f"; the master configures {want}")
            + " (read back: the check starts no PDOs, so their rate is not measured)")


def _resolution_detail(r: Reading) -> str:
    increments, revolutions = r.values
    return f"{increments} increments / {revolutions} rev; the controller needs {r.counts_per_rev} increments/rev"


def _gauge(r: Reading) -> CheckItem:
    """The gauge line: one GaugeFrame per SYNC this check sent, on the SYNC's counter."""
    return gauge_item(r.heard.gauges, r.heard.syncs, "SYNCs", cia301.next_sync_counter)


def _ids(r: Reading) -> CheckItem:
    """The ids line: no other node on the ids of this arm's controller or on the master's heartbeat id."""
    return ids_item(r.heard.foreign_flexlink, "this arm's controller ids and the master's heartbeat id")


ROWS = (
    Row("drive found", (), lambda r: bool(r.heard.heartbeats),
        lambda r: f"{len(r.heard.heartbeats)} heartbeats of node {r.drive_node_id} "
                  f"(0x{cia301.HEARTBEAT_BASE + r.drive_node_id:03X})"),
    Row("identity {0}", _subs(0x1018, 1, "<I", "<I", "<I"), lambda r: True,
        lambda r: "vendor id 0x{:08X}, product code 0x{:08X}, revision 0x{:08X}".format(*r.values)),
    Row(f"device type {{0}} = {CIA402_PROFILE}", _subs(0x1000, 0, "<I"),
        lambda r: r.values[0] & 0xFFFF == CIA402_PROFILE,
        lambda r: f"0x{r.values[0]:08X}: profile {r.values[0] & 0xFFFF}, additional information "
                  f"0x{r.values[0] >> 16:04X}"),
    Row("NMT state", (), lambda r: _nmt_state(r) in (cia301.STATE_PRE_OPERATIONAL, cia301.STATE_OPERATIONAL),
        _nmt_detail),
    Row("statusword {0}", _subs(0x6041, 0, "<H"),
        lambda r: states.state_of(r.values[0]) not in (states.FAULT, states.OPERATION_ENABLED),
        lambda r: f"0x{r.values[0]:04X}: {states.state_of(r.values[0]) or 'no state'} "
                  "(allowed: not FAULT, not OPERATION ENABLED)"),
    Row(f"cyclic synchronous torque ({{0}} bit {CST_MODE_BIT})", _subs(0x6502, 0, "<I"), _cst_supported,
        lambda r: f"0x{r.values[0]:08X}: mode {states.MODE_CYCLIC_SYNCHRONOUS_TORQUE} "
                  + ("supported" if _cst_supported(r) else "not supported")),
    Row("max torque {0}", _subs(0x6072, 0, "<H") + _subs(0x6076, 0, "<I"),
        _max_torque_ok, _max_torque_detail),
    Row("heartbeat producer {0}", _subs(0x1017, 0, "<H"), lambda r: 0 < r.values[0] <= HEARTBEAT_MAX_S * 1e3,
        lambda r: f"{r.values[0]} ms; allowed 0 < {r.objects[0].label} <= {HEARTBEAT_MAX_S * 1e3:.0f} ms"),
    Row("consumer heartbeat {0}", (SdoObject(0x1016, 0, "<B", entries="<I"),), _consumer_ok, _consumer_detail),
    Row("TPDO1 feedback mapping", _subs(0x1800, 1, "<I", "<B") + _subs(0x1A00, 0, "<B", *["<I"] * len(TPDO1_MAPPING)),
        lambda r: r.values == _tpdo1_expected(r), _tpdo1_detail),
    Row("encoder resolution {0}", _subs(0x608F, 1, "<I", "<I"),
        lambda r: r.values[1] > 0 and r.values[0] == r.counts_per_rev * r.values[1], _resolution_detail),
    Row(GAUGE_LINE, (), lambda r: _gauge(r).passed, lambda r: _gauge(r).detail),
    Row(IDS_LINE, (), lambda r: _ids(r).passed, lambda r: _ids(r).detail),
)
READS = tuple(obj for row in ROWS for obj in row.objects)
"""The objects the check reads, in row order; the entries of an array (0x1016) are added when its count is read."""


class _SdoReader:
    """The check's SDO client: one expedited upload at a time, ``SDO_TIMEOUT_S`` each."""

    def __init__(self, bus: can.BusABC, node_id: int, heard: CiA402Heard) -> None:
        self.bus, self.node_id, self.heard = bus, node_id, heard
        self.reads = list(READS)
        self.pending: SdoObject | None = None
        self.sent_s = 0.0
        self.misses = 0

    @property
    def done(self) -> bool:
        return self.pending is None and (not self.reads or self.misses >= SDO_MISSES_MAX)

    def poll(self, now_s: float) -> None:
        """Give up a read unanswered for ``SDO_TIMEOUT_S``; send the next one."""
        if self.pending is not None and now_s - self.sent_s > SDO_TIMEOUT_S:
            self.heard.objects[self.pending.key], self.pending = None, None
            self.misses += 1
        if self.pending is None and not self.done:
            self.pending, self.sent_s = self.reads.pop(0), now_s
            self.bus.send(cia301.sdo_upload(self.node_id, *self.pending.key))

    def on_answer(self, frame: can.Message) -> None:
        answer = cia301.decode_sdo_response(frame)
        if answer is None or self.pending is None or self.pending.key != (answer.index, answer.subindex):
            return
        self.heard.objects[self.pending.key] = answer.abort_code or answer.data
        if self.pending.entries is not None and not answer.abort_code and answer.data:
            count = min(answer.data[0], cia301.NODE_ID_MAX)
            self.reads[:0] = [self.pending.entry(sub) for sub in range(1, count + 1)]
        self.pending, self.misses = None, 0

    def give_up(self) -> None:
        for obj in ([self.pending] if self.pending is not None else []) + self.reads:
            self.heard.objects[obj.key] = None


def listen_cia402(bus: can.BusABC, drive_node_id: int, arm_node_id: int, period_s: float, listen_s: float,
                  master_node_id: int = DEFAULT_MASTER_NODE_ID) -> CiA402Heard:
    """Listen for ``listen_s`` [s], sending SYNC every ``period_s`` [s] and reading ``READS`` by SDO
    (the reads may go on ``READ_EXTRA_S`` beyond the window); what the drive and the gauge node said."""
    heard = CiA402Heard()
    reader = _SdoReader(bus, drive_node_id, heard)
    bystanders = Bystanders(arm_node_id, frozenset({cia301.HEARTBEAT_BASE + master_node_id}))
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
        else:
            bystanders.note(heard, frame)
    reader.give_up()
    return heard


def cia402_checklist(heard: CiA402Heard, drive_node_id: int, controller_torque_limit_nm: float,
                     counts_per_rev: int, master_node_id: int = DEFAULT_MASTER_NODE_ID,
                     gear_ratio: float = 1.0) -> list[CheckItem]:
    """One line per row of ``ROWS`` from what was heard and read back (see the module docstring);
    ``controller_torque_limit_nm`` [N*m, at the hub] and ``counts_per_rev`` [increments/rev] are the controller's,
    ``gear_ratio`` the arm's (motor revolutions per hub revolution)."""
    reading = Reading((), (), heard, drive_node_id, controller_torque_limit_nm, counts_per_rev, master_node_id,
                      gear_ratio)
    return [row.item(reading) for row in ROWS]
