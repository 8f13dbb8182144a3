"""The flexlink CAN protocol: encode and decode frames from ``flexlink.dbc``.

The DBC is the single source of truth (see ``docs/protocol.md``). It lists the ids of node
id 0; an arm (controller, plant or drive, gauge node) with node id ``n`` (0..7) uses
``id = base id + n``. Every base id is a multiple of 8 in 0x680..0x6F8, so ``id & 0x7F8`` is
the base and ``id & 0x007`` the node id, and no flexlink id is one a CANopen or ODrive node
uses by default (``hil.can.id_plan``).

Messages that have ``crc`` and ``counter`` signals are E2E protected (``hil.can.e2e``): the
``Encoder`` fills in the rolling counter and CRC, the ``Decoder`` checks them. Signals are
carried as raw integers (the wire values: counts, Q15, ...); ``DecodedFrame.physical()``
applies the DBC scaling for logs and plots.

Nothing in the receive path raises on bad input: a frame whose id is not a flexlink id of
this node is ``foreign``, a known frame the receiver does not consume is ``ignored``, a
malformed one (wrong length, bad CRC, bad counter, a second sender's frame) is dropped; all are
counted in ``FrameCounters``. A well-formed frame carrying a value its signal cannot mean (a
number outside the signal's DBC value table, a NaN or infinite float) is decoded with its raw
value and named in ``DecodedFrame.out_of_range`` (counted in ``out_of_range``); the receiver
decides what to do with it.

Per-sample frames are the HIL's hot path, so integer messages with raw values go through
``FastCodec``: a little-endian bit-field codec built once from the same DBC signals
(start bit, length, signedness, raw range). It handles exactly the inputs it can prove equal
to cantools (ints inside each signal's DBC range, 8-byte payloads) and hands everything else
to cantools, errors included; ``tests/can/test_protocol.py`` compares the two on random frames.

A bus tap checks and decodes frames a block at a time (``Decoder.decode_block``): frame records
(``FRAME_RECORD_DTYPE``, the UDS wire layout) grouped by id, each stream's E2E check, bit fields and
DBC value checks as array operations (``FastCodec.decode_words``, ``FastCodec.physical_columns``); a
stream whose frames are not all in sequence, and every frame that is not a plain 8-byte data frame,
goes through ``decode`` frame by frame, so the counters and the values are the frame-by-frame ones
(tested on random and damaged blocks).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from functools import cache
from pathlib import Path

import can
import cantools
import numpy as np
from cantools.database.can import Database, Message

from hil.can.e2e import COUNTER_MODULUS, FRAME_LENGTH, E2EChecker, E2EStatus, protect

DBC_PATH = Path(__file__).with_name("flexlink.dbc")
PROTOCOL_VERSION = 5
"""2: ids moved to 0x680..0x6FF (node ids 0..7), GaugeFrame added. 3: SecOcAuth (authenticated host
commands and sensor samples), ParamAck answers every ModeCommand (request 3), fault code 4 ENVELOPE,
param ids 7..9 (tip_blend, strain_rate_weight, c3b), the E2E ``conflicting`` status. 4: TorqueCommand
``stop_request`` (NONE, STO, SS1, SS2: the stop function the drive executes, ``docs/safety.md``). 5: SecOcAuth of TorqueCommand (secured_message 5;
the plant stops on a missing or bad one) and the trip sync (HeartbeatController, secured_message 6): the
controller's trip counter in NVM, every freshness value ``trip << 32 | count`` (``docs/security.md``)."""
SECURED_BY_FRESHNESS = ("ModeCommand", "ParamCommand", "Setpoint", "SecOcAuth")
"""Streams whose order is the SecOC freshness value, not the 4-bit counter: E2E checks length and CRC only."""
NODE_ID_MAX = 7
NODE_ID_MASK = 0x007
BASE_ID_MASK = 0x7F8
STANDARD_ID_MASK = 0x7FF
SAMPLE_COUNTER_MODULUS = 1 << 16
FRAME_RECORD_DTYPE = np.dtype([("timestamp_s", "<f8"), ("arbitration_id", "<u4"), ("flags", "u1"), ("dlc", "u1"),
                               ("data", "u1", (FRAME_LENGTH,))])
"""One frame as a block decoder takes it: the UDS wire record's layout (``hil.can.transport.wire``, 22 bytes):
timestamp [s], id, flags (bit 0 extended, 1 remote, 2 error frame), DLC, data zero padded to 8 bytes."""
RECORD_EXTENDED, RECORD_REMOTE, RECORD_ERROR = 0x01, 0x02, 0x04

Signals = dict[str, int | float]


@cache
def database() -> Database:
    """The flexlink DBC, loaded once."""
    return cantools.database.load_file(str(DBC_PATH))


def check_node_id(node_id: int) -> None:
    """Raise ``ValueError`` unless ``node_id`` is an integer in 0..7."""
    if not isinstance(node_id, int) or isinstance(node_id, bool) or not 0 <= node_id <= NODE_ID_MAX:
        raise ValueError(f"node_id = {node_id!r} is not allowed; allowed 0 <= node_id <= {NODE_ID_MAX}")


def message(name: str) -> Message:
    """The DBC definition of message ``name`` (``ValueError`` naming the known ones if absent)."""
    try:
        return database().get_message_by_name(name)
    except KeyError:
        known = ", ".join(m.name for m in database().messages)
        raise ValueError(f"unknown flexlink message {name!r}; known: {known}") from None


def frame_id(name: str, node_id: int = 0) -> int:
    """Arbitration id of message ``name`` for node id ``node_id``."""
    check_node_id(node_id)
    return message(name).frame_id + node_id


def messages_between(sender: str, receiver: str) -> tuple[str, ...]:
    """Names of the messages ``sender`` sends and ``receiver`` reads (the DBC's senders and signal receivers), in DBC order."""
    return tuple(m.name for m in database().messages
                 if sender in m.senders and any(receiver in s.receivers for s in m.signals))


def receive_filters(names: Iterable[str], node_id: int = 0) -> list[dict[str, int | bool]]:
    """python-can ``can_filters`` passing exactly the (standard-format) ids of messages ``names`` of ``node_id``.

    A node opens its bus with these, so SocketCAN (in the kernel) and the UDS broker (before
    fan-out) deliver it nothing else: no truth, telemetry, other nodes' or foreign frames.
    """
    return [{"can_id": frame_id(name, node_id), "can_mask": STANDARD_ID_MASK, "extended": False} for name in names]


def is_protected(msg: Message) -> bool:
    """True when ``msg`` carries the E2E ``crc`` and ``counter`` signals."""
    names = {s.name for s in msg.signals}
    return {"crc", "counter"} <= names


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """One raw integer signal in the 64-bit little-endian payload word.

    start: DBC start bit (little-endian numbering, bit 0 = LSB of byte 0); length: bits;
    sign_bit: ``1 << (length - 1)`` for signed signals, 0 for unsigned; low, high: the raw
    values cantools accepts (DBC [min, max] with its scale tolerance, within the bit width).
    """

    name: str
    start: int
    length: int
    sign_bit: int
    low: int
    high: int

    @property
    def mask(self) -> int:
        """``length`` one bits."""
        return (1 << self.length) - 1


class FastCodec:
    """Raw-value encode/decode of one DBC message without cantools (see the module docstring).

    ``msg``: the cantools message it stands in for. ``fast`` is False when the message has a
    signal the bit-field codec does not cover (float, big-endian, non-positive scale) or is
    multiplexed or not 8 bytes long; every call then goes to cantools. Values outside a
    field's ``low..high``, non-int values and ``scaling=True`` always go to cantools.
    """

    def __init__(self, msg: Message) -> None:
        self.msg = msg
        self.names = frozenset(s.name for s in msg.signals)
        self.protected = is_protected(msg)
        plain = msg.length == FRAME_LENGTH and not msg.is_multiplexed()
        specs = [_field_spec(s) for s in msg.signals] if plain else [None]
        self.fast = None not in specs
        self.fields: tuple[FieldSpec, ...] = tuple(specs) if self.fast else ()
        self._packing = tuple((f.name, f.start, f.mask, f.low, f.high) for f in self.fields)
        self._unpacking = tuple((f.name, f.start, f.mask, f.sign_bit, f.sign_bit << 1) for f in self.fields)
        self._to_physical = tuple((s.name, s.conversion.raw_to_scaled) for s in msg.signals)
        physical = [_physical_spec(s) for s in msg.signals] if plain else [None]
        self.physical: tuple[PhysicalSpec, ...] | None = None if None in physical else tuple(physical)
        """Physical values (``scaling=True``) and float32 signals: set when every signal is an integer field
        or a float32 of scale 1 and offset 0 (PlantTruthAngles, PlantTruthModal)."""
        self.columns: tuple[ColumnSpec, ...] | None = None if self.physical is None else tuple(
            _column_spec(s, p) for s, p in zip(msg.signals, self.physical))
        """The array decoder's signals (``decode_words``): set with ``physical``."""

    def encode(self, values: Mapping[str, int | float], scaling: bool) -> bytes:
        """The payload of ``values`` (every signal present); as ``msg.encode(values, scaling=scaling)``."""
        data = self.encode_given(values, scaling)
        return self.msg.encode(values, scaling=scaling) if data is None else data

    def encode_given(self, values: Mapping[str, int | float], scaling: bool) -> bytes | None:
        """The payload of ``values``, a signal not given being 0, when this codec can prove it equal to cantools'
        (see the class docstring); None when only cantools can judge the values."""
        if self.fast and not scaling:
            word = 0
            get = values.get
            for name, start, mask, low, high in self._packing:
                v = get(name, 0)
                if type(v) is not int or not low <= v <= high:
                    return None
                word |= (v & mask) << start
            return word.to_bytes(FRAME_LENGTH, "little")
        if self.physical is not None:
            word = _physical_word(self.physical, values, scaling)
            if word is not None:
                return word.to_bytes(FRAME_LENGTH, "little")
        return None

    def decode(self, data: bytes) -> Signals:
        """Raw signal values of ``data``; as ``msg.decode(data, decode_choices=False, scaling=False)``."""
        if not self.fast or len(data) != FRAME_LENGTH:
            return dict(self.msg.decode(data, decode_choices=False, scaling=False))
        word = int.from_bytes(data, "little")
        signals: Signals = {}
        for name, start, mask, sign_bit, wrap in self._unpacking:
            v = (word >> start) & mask
            signals[name] = v - wrap if v & sign_bit else v
        return signals


    def decode_words(self, words: np.ndarray) -> dict[str, np.ndarray]:
        """Raw signal columns of the little-endian payload words ``words`` (uint64), as ``decode`` of each
        payload gives them: int64 for the integer fields, float64 for the float32 signals (``columns`` set)."""
        raw = {}
        for spec in self.columns:
            bits = (words >> np.uint64(spec.start)) & np.uint64(spec.mask)
            if spec.float32:
                with np.errstate(invalid="ignore"):  # a signalling NaN's bits
                    raw[spec.name] = bits.astype(np.uint32).view(np.float32).astype(np.float64)
            else:
                value = bits.astype(np.int64)
                raw[spec.name] = value - (value & spec.sign_bit) * 2 if spec.sign_bit else value
        return raw

    def physical_columns(self, raw: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The physical columns of ``decode_words``' raw columns, in the message's signal order: each value
        what the signal's cantools conversion gives (``physical_values``; int64 where it gives ints)."""
        physical = {}
        for spec in self.columns:
            column = raw[spec.name]
            if spec.identity:
                physical[spec.name] = column
            elif spec.integer:
                physical[spec.name] = column * spec.scale + spec.offset
            else:
                physical[spec.name] = column.astype(np.float64) * spec.scale + spec.offset
        return physical

    def physical_values(self, raw: Mapping[str, int | float]) -> Signals:
        """The physical values of the raw ``raw`` (what ``decode`` gives): each signal's own cantools conversion,
        in the message's signal order; as ``msg.decode(data, decode_choices=False, scaling=True)``."""
        return {name: to_physical(raw[name], False) for name, to_physical in self._to_physical}


def _field_spec(signal) -> FieldSpec | None:
    """The ``FieldSpec`` of a cantools signal, or None when the bit-field codec cannot encode it."""
    scale, offset = signal.scale, signal.offset
    if signal.is_float or signal.byte_order != "little_endian" or not scale > 0:
        return None
    sign_bit = (1 << (signal.length - 1)) if signal.is_signed else 0
    low, high = -sign_bit, (1 << signal.length) - 1 - sign_bit
    tolerance = abs(scale) * 1e-6  # cantools' range check: min - |scale| 1e-6 <= raw scale + offset <= max + ...
    if signal.minimum is not None:
        low = max(low, math.ceil((signal.minimum - tolerance - offset) / scale))
    if signal.maximum is not None:
        high = min(high, math.floor((signal.maximum + tolerance - offset) / scale))
    return FieldSpec(signal.name, signal.start, signal.length, sign_bit, low, high)


@dataclass(frozen=True, slots=True)
class PhysicalSpec:
    """One signal of the physical-value encoder: its integer field (``field``; None for a float32), the DBC
    range of its physical value and cantools' own physical-to-raw conversion (its rounding)."""

    name: str
    start: int
    field: FieldSpec | None
    minimum: float
    maximum: float
    to_raw: Callable[[float], int | float]


FLOAT32 = struct.Struct("<f")


@dataclass(frozen=True, slots=True)
class ColumnSpec:
    """One signal of the array decoder: its bits (``start``, ``mask``, ``sign_bit`` as in ``FieldSpec``; a float32
    when ``float32``) and its cantools conversion ``raw * scale + offset`` (``identity``: the raw value itself;
    ``integer``: an int result)."""

    name: str
    start: int
    mask: int
    sign_bit: int
    float32: bool
    identity: bool
    integer: bool
    scale: int | float
    offset: int | float


def _column_spec(signal, physical: PhysicalSpec) -> ColumnSpec:
    """The ``ColumnSpec`` of a signal the physical-value encoder covers (``physical``)."""
    conversion = signal.conversion
    conversion = getattr(conversion, "_conversion", conversion)  # a value table's numeric conversion
    identity = type(conversion).__name__ == "IdentityConversion"
    integer = not signal.is_float and type(conversion.raw_to_scaled(1, False)) is int
    field_ = physical.field
    if field_ is None:
        return ColumnSpec(signal.name, signal.start, 0xFFFFFFFF, 0, True, identity, False, signal.scale, signal.offset)
    return ColumnSpec(signal.name, signal.start, field_.mask, field_.sign_bit, False, identity, integer,
                      conversion.scale, conversion.offset)


def _physical_spec(signal) -> PhysicalSpec | None:
    """The ``PhysicalSpec`` of a cantools signal (a DBC range is required), or None when it is not covered."""
    if signal.byte_order != "little_endian" or signal.minimum is None or signal.maximum is None:
        return None
    if signal.is_float:
        if signal.length != 32 or signal.scale != 1 or signal.offset != 0:
            return None
        return PhysicalSpec(signal.name, signal.start, None, signal.minimum, signal.maximum, signal.conversion.numeric_scaled_to_raw)
    spec = _field_spec(signal)
    if spec is None:
        return None
    return PhysicalSpec(signal.name, signal.start, spec, signal.minimum, signal.maximum, signal.conversion.numeric_scaled_to_raw)


def _physical_word(specs: tuple[PhysicalSpec, ...], values: Mapping[str, int | float], scaling: bool) -> int | None:
    """The payload word of ``values`` as cantools encodes them, or None for a value it would have to judge.

    Taken here: finite ints and floats inside the signal's DBC range (physical with ``scaling``, which cantools'
    range check accepts whatever its tolerance) whose raw value (cantools' conversion: its rounding) lies inside
    the field; a float32 signal carries the value's IEEE single bits. Anything else goes to cantools."""
    word = 0
    for spec in specs:
        v = values.get(spec.name, 0)
        kind = type(v)
        field_ = spec.field
        if field_ is not None and not scaling:
            if kind is not int or not field_.low <= v <= field_.high:
                return None
            word |= (v & field_.mask) << spec.start
            continue
        if (kind is not int and kind is not float) or not spec.minimum <= v <= spec.maximum:
            return None  # NaN fails the range too
        if field_ is None:
            try:
                word |= int.from_bytes(FLOAT32.pack(v), "little") << spec.start
            except OverflowError:
                return None
            continue
        raw = spec.to_raw(v)
        if type(raw) is not int or not field_.low <= raw <= field_.high:
            return None
        word |= (raw & field_.mask) << spec.start
    return word


@cache
def codec(name: str) -> FastCodec:
    """The ``FastCodec`` of message ``name`` (``ValueError`` naming the known ones if absent)."""
    return FastCodec(message(name))


@cache
def _value_checks(name: str) -> tuple[tuple[tuple[str, frozenset[int]], ...], tuple[str, ...]]:
    """(signals with a value table and their allowed raw values, float signals) of message ``name``."""
    msg = message(name)
    tables = tuple((s.name, frozenset(int(v) for v in s.choices)) for s in msg.signals if s.choices)
    return tables, tuple(s.name for s in msg.signals if s.is_float)


def out_of_range(name: str, signals: Mapping[str, int | float]) -> tuple[str, ...]:
    """The signals of message ``name`` whose raw value is not in their DBC value table or not finite."""
    tables, floats = _value_checks(name)
    bad = tuple(s for s, allowed in tables if signals[s] not in allowed)
    return bad + tuple(s for s in floats if not math.isfinite(signals[s]))


@dataclass
class FrameCounters:
    """Frame statistics of one node or one run (all counts since creation).

    sent: frames encoded for sending. received: frames given to the decoder.
    accepted: frames decoded and handed on. foreign: id not a flexlink id of this node
    (or extended/remote/error/FD frame). ignored: flexlink frames this receiver does not
    consume. wrong_length, bad_crc, repeated, conflicting, out_of_order, stale: E2E rejections
    (see ``hil.can.e2e``). undecodable: unprotected frames cantools could not decode.
    ``received = accepted + foreign + ignored + the rejections``: every frame is in exactly one.
    lost: frames missing between accepted ones (counter gaps). out_of_range: accepted frames
    with a value outside its signal's table or a non-finite float (a flag, also in accepted).
    """

    sent: int = 0
    received: int = 0
    accepted: int = 0
    foreign: int = 0
    ignored: int = 0
    wrong_length: int = 0
    bad_crc: int = 0
    repeated: int = 0
    conflicting: int = 0
    out_of_order: int = 0
    stale: int = 0
    undecodable: int = 0
    lost: int = 0
    out_of_range: int = 0

    @property
    def dropped(self) -> int:
        """Received frames that were not accepted, whatever the reason."""
        return self.received - self.accepted

    def as_dict(self) -> dict[str, int]:
        """All counts, ``dropped`` included, for summaries and logs."""
        return {**asdict(self), "dropped": self.dropped}


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    """One accepted frame: message name, id, reception time, raw signal values and the names of
    the signals whose value is outside their DBC value table or not finite (``out_of_range``)."""

    name: str
    arbitration_id: int
    timestamp_s: float
    data: bytes
    signals: Signals
    out_of_range: tuple[str, ...] = ()

    def raw(self) -> can.Message:
        """The frame as it came off the bus (id, bytes and timestamp: what a MAC covers)."""
        return can.Message(arbitration_id=self.arbitration_id, data=self.data, is_extended_id=False,
                           timestamp=self.timestamp_s)

    def physical(self) -> Signals:
        """Signal values with the DBC scaling applied (e.g. ``torque_q15`` as a fraction): cantools' conversions
        of the raw ``signals`` (the decoder's, cantools' own bits)."""
        return codec(self.name).physical_values(self.signals)


@dataclass
class Encoder:
    """Builds the frames one node sends; keeps one rolling counter per message."""

    node_id: int = 0
    counters: FrameCounters = field(default_factory=FrameCounters)
    _rolling: dict[str, int] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        check_node_id(self.node_id)

    def encode(self, name: str, signals: Mapping[str, int | float], *, counter: int | None = None,
               scaling: bool = False, timestamp_s: float = 0.0) -> can.Message:
        """A ``can.Message`` of message ``name`` with ``signals``; unnamed signals are 0.

        Values are raw wire integers unless ``scaling`` (then physical values). For E2E
        messages ``counter`` and ``crc`` must not be given in ``signals``: the rolling
        counter (or the explicit ``counter``) and the CRC are filled in.
        """
        fields = codec(name)
        self._check(fields, signals)
        arbitration_id = fields.msg.frame_id + self.node_id
        rolling = (self._next_counter(name) if counter is None else counter) if fields.protected else 0
        data = fields.encode_given(signals, scaling)  # counter and crc not given: 0, as protect needs them
        if data is None:
            values = {signal: signals.get(signal, 0) for signal in fields.names}
            data = fields.msg.encode(values, scaling=scaling)
        if fields.protected:
            data = protect(arbitration_id, data, rolling)
        self.counters.sent += 1
        return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False,
                           timestamp=timestamp_s)

    @staticmethod
    def _check(fields: FastCodec, signals: Mapping[str, int | float]) -> None:
        """``ValueError`` for a signal the message lacks, or a crc or counter given for an E2E message."""
        names = fields.names
        if not names.issuperset(signals):
            unknown = set(signals) - names
            raise ValueError(f"{fields.msg.name} has no signal(s) {sorted(unknown)}; it has {sorted(names)}")
        if fields.protected and ("crc" in signals or "counter" in signals):
            raise ValueError(f"{fields.msg.name}: crc and counter are filled in by the encoder")

    def _next_counter(self, name: str) -> int:
        value = self._rolling.get(name, 0)
        self._rolling[name] = (value + 1) % COUNTER_MODULUS
        return value


class Decoder:
    """Checks and decodes the frames one node receives.

    node_id: the pair's node id; frames of other node ids are foreign.
    accept: names of the messages this node consumes (default: all); others are ignored —
        the controller passes its own list, which never contains PlantTruth*.
    max_delta, max_age_s: E2E checker settings (see ``hil.can.e2e.E2EChecker``).
    ageless: messages checked without ``max_age_s`` (the controller's SecOcAuth: it is checked after the step on
        the sample it follows, so its age is the step's time, not the data's; its freshness value guards replay).
    """

    def __init__(self, node_id: int = 0, accept: Iterable[str] | None = None, *, max_delta: int = 3,
                 max_age_s: float | None = None, ageless: Iterable[str] = ()) -> None:
        check_node_id(node_id)
        self.node_id = node_id
        names = [m.name for m in database().messages] if accept is None else list(accept)
        self.accept = {name: message(name) for name in names}
        self.counters = FrameCounters()
        self._checkers = {
            name: E2EChecker(msg.frame_id + node_id, max_delta=max_delta,
                             max_age_s=None if name in ageless else max_age_s, sequence=name not in SECURED_BY_FRESHNESS)
            for name, msg in self.accept.items() if is_protected(msg)
        }

    def decode(self, frame: can.Message, now_s: float | None = None) -> DecodedFrame | None:
        """The decoded frame, or ``None`` (counted) when it is foreign, ignored or malformed."""
        self.counters.received += 1
        msg = self._lookup(frame)
        if msg is None:
            self.counters.foreign += 1
            return None
        if msg.name not in self.accept:
            self.counters.ignored += 1
            return None
        data = bytes(frame.data)
        if not self._passes_checks(msg, data, frame.timestamp, now_s):
            return None
        try:
            signals = codec(msg.name).decode(data)
        except Exception:  # cantools raises several types; none may escape the receive path
            self.counters.undecodable += 1
            return None
        self.counters.accepted += 1
        bad = out_of_range(msg.name, signals)
        self.counters.out_of_range += bool(bad)
        return DecodedFrame(msg.name, frame.arbitration_id, frame.timestamp, data, signals, bad)

    def decode_block(self, records: np.ndarray) -> tuple[list[DecodedColumns], list[tuple[int, DecodedFrame]]]:
        """Check and decode the frame records ``records`` (``FRAME_RECORD_DTYPE``, in bus order) as ``decode``
        of each in turn would, with the same counters: ``(columns, frames)``, the accepted frames as columns per
        message and, for the ones decoded frame by frame (and the accepted ones out of range), as
        ``(position in records, DecodedFrame)``. Positions are increasing within each."""
        ids, data = records["arbitration_id"], records["data"]
        plain = (records["flags"] == 0) & (records["dlc"] == FRAME_LENGTH) & (ids & NODE_ID_MASK == self.node_id)
        columns: list[DecodedColumns] = []
        frames = [(int(i), d) for i in np.flatnonzero(~plain) if (d := self.decode(record_message(records[i])))]
        plain_ids = ids[plain]
        for frame_id in np.unique(plain_ids).tolist():
            index = np.flatnonzero(plain)[plain_ids == frame_id]
            msg = self._lookup_id(frame_id)
            fields = None if msg is None or msg.name not in self.accept else codec(msg.name)
            if fields is None:
                self.counters.received += len(index)
                setattr(self.counters, "foreign" if msg is None else "ignored",
                        getattr(self.counters, "foreign" if msg is None else "ignored") + len(index))
                continue
            checker = self._checkers.get(msg.name)
            if fields.columns is None or (checker is not None and not self._accepts(checker, data[index])):
                frames += [(int(i), d) for i in index if (d := self.decode(record_message(records[i])))]
                continue
            self.counters.received += len(index)
            self.counters.accepted += len(index)
            decoded = self._columns_of(msg.name, frame_id, index, records, fields, frames)
            if decoded is not None:
                columns.append(decoded)
        frames.sort(key=lambda item: item[0])
        return columns, frames

    def _accepts(self, checker: E2EChecker, data: np.ndarray) -> bool:
        """The stream's E2E check of its frames ``data`` (n x 8 bytes) as one block (``E2EChecker.accept_block``),
        its lost frames counted; False (nothing changed) when a frame would not be ok."""
        lost_before = checker.lost
        if not checker.accept_block(data):
            return False
        self.counters.lost += checker.lost - lost_before
        return True

    def _columns_of(self, name: str, frame_id: int, index: np.ndarray, records: np.ndarray, fields: FastCodec,
                    frames: list[tuple[int, DecodedFrame]]) -> DecodedColumns | None:
        """The accepted frames ``index`` of message ``name`` as columns; those out of range go to ``frames``."""
        words = records["data"][index].copy().view("<u8").reshape(-1)
        raw = fields.decode_words(words)
        tables, floats = _value_checks(name)
        bad = np.zeros(len(index), dtype=bool)
        for signal, allowed in tables:
            bad |= ~np.isin(raw[signal], np.fromiter(allowed, dtype=np.int64))
        for signal in floats:
            bad |= ~np.isfinite(raw[signal])
        if bad.any():
            self.counters.out_of_range += int(bad.sum())
            for k in np.flatnonzero(bad).tolist():
                signals = {signal: column[k].item() for signal, column in raw.items()}
                record = records[index[k]]
                frames.append((int(index[k]), DecodedFrame(name, frame_id, float(record["timestamp_s"]),
                                                           record["data"].tobytes(), signals,
                                                           out_of_range(name, signals))))
            keep = ~bad
            index, raw = index[keep], {signal: column[keep] for signal, column in raw.items()}
        if not len(index):
            return None
        return DecodedColumns(name, index, records["timestamp_s"][index], raw)

    def _lookup_id(self, frame_id: int) -> Message | None:
        try:
            return database().get_message_by_frame_id(frame_id & BASE_ID_MASK)
        except KeyError:
            return None

    def forget_counters(self) -> None:
        """Forget every E2E stream's last rolling counter: the next frame of each starts it afresh."""
        for checker in self._checkers.values():
            checker.forget()

    def _lookup(self, frame: can.Message) -> Message | None:
        if frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame or frame.is_fd:
            return None
        if frame.arbitration_id & NODE_ID_MASK != self.node_id:
            return None
        try:
            return database().get_message_by_frame_id(frame.arbitration_id & BASE_ID_MASK)
        except KeyError:
            return None

    def _passes_checks(self, msg: Message, data: bytes, timestamp_s: float, now_s: float | None) -> bool:
        checker = self._checkers.get(msg.name)
        if checker is None:
            if len(data) == FRAME_LENGTH:
                return True
            self.counters.wrong_length += 1
            return False
        lost_before = checker.lost
        status = checker.check(data, timestamp_s, now_s)
        self.counters.lost += checker.lost - lost_before
        if status is E2EStatus.OK:
            return True
        setattr(self.counters, status.value, getattr(self.counters, status.value) + 1)
        return False


@dataclass(frozen=True)
class DecodedColumns:
    """Accepted frames of one message from a block (``Decoder.decode_block``), in bus order: their positions in the
    block (``index``), reception times [s] and raw signal columns (``FastCodec.decode_words``); none out of range."""

    name: str
    index: np.ndarray
    timestamp_s: np.ndarray
    raw: dict[str, np.ndarray]

    def physical(self) -> dict[str, np.ndarray]:
        """The physical columns (``DecodedFrame.physical`` of each frame)."""
        return codec(self.name).physical_columns(self.raw)


def record_message(record: np.void) -> can.Message:
    """The ``can.Message`` of one frame record (``FRAME_RECORD_DTYPE``), as the UDS transport builds it."""
    flags, dlc = int(record["flags"]), int(record["dlc"])
    return can.Message(timestamp=float(record["timestamp_s"]), arbitration_id=int(record["arbitration_id"]),
                       is_extended_id=bool(flags & RECORD_EXTENDED), is_remote_frame=bool(flags & RECORD_REMOTE),
                       is_error_frame=bool(flags & RECORD_ERROR), dlc=dlc,
                       data=b"" if flags & RECORD_REMOTE else record["data"].tobytes()[:dlc], is_rx=True)


_RECORD = struct.Struct("<dIBB8s")
"""``FRAME_RECORD_DTYPE`` as a struct."""


def frame_record(frame: can.Message) -> bytes | None:
    """The frame record (``FRAME_RECORD_DTYPE``) of ``frame`` as bytes, or None when it has none (``frame_records``)."""
    data = bytes(frame.data)
    if frame.is_fd or frame.dlc > FRAME_LENGTH or len(data) != (0 if frame.is_remote_frame else frame.dlc):
        return None
    flags = (RECORD_EXTENDED * frame.is_extended_id) | (RECORD_REMOTE * frame.is_remote_frame) \
        | (RECORD_ERROR * frame.is_error_frame)
    return _RECORD.pack(frame.timestamp, frame.arbitration_id, flags, frame.dlc, data)


def frame_records(frames: Iterable[can.Message]) -> np.ndarray | None:
    """The frame records (``FRAME_RECORD_DTYPE``) of ``frames``, or None when one is not a classic frame a
    record holds (CAN FD, more than 8 bytes, data not as long as its DLC says)."""
    records = [frame_record(frame) for frame in frames]
    if None in records:
        return None
    return np.frombuffer(b"".join(records), dtype=FRAME_RECORD_DTYPE)


class SampleCounterTracker:
    """Rebuilds the plant's 16-bit sample counter from SensorFrame's 4-bit rolling counter.

    The plant starts its sample counter at 0 and sends one SensorFrame per sample with
    ``counter = sample_counter mod 16``. Feed ``update`` the counter of every *accepted*
    SensorFrame; the result is exact while fewer than 16 samples pass between accepted
    frames (the controller's sensor timeout faults long before that).
    """

    def __init__(self) -> None:
        self.value: int | None = None

    def update(self, counter: int) -> int:
        """The full sample counter (mod 65536) of the frame whose rolling counter is ``counter``."""
        if not 0 <= counter < COUNTER_MODULUS:
            raise ValueError(f"counter = {counter!r} must be in 0..{COUNTER_MODULUS - 1}")
        if self.value is None:
            self.value = counter
        else:
            self.value = (self.value + (counter - self.value) % COUNTER_MODULUS) % SAMPLE_COUNTER_MODULUS
        return self.value


class SampleUnwrapper:
    """The plant's sample number from the 16-bit sample counters of its truth frames.

    Truth frames carry no CRC, so a corrupted counter must not move the count: a step forward
    of more than ``MAX_JUMP`` samples (or backwards) after the first frame is ignored.
    """

    MAX_JUMP = 16

    def __init__(self) -> None:
        self.value = -1

    def update(self, counter: int) -> int:
        """The unwrapped sample number after a frame with 16-bit ``counter``."""
        if self.value < 0:
            self.value = counter
        elif (step := (counter - self.value) % 65536) <= self.MAX_JUMP:
            self.value += step
        return self.value
