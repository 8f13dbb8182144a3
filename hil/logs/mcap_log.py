"""MCAP run logs: one file per run, JSON messages with JSON schemas (Foxglove plots them).

``RunLog`` writes zstd-compressed chunks of at most ``CHUNK_SIZE_BYTES`` and closes a chunk
at least every ``FLUSH_INTERVAL_S`` while messages arrive, straight to the kernel (the file
is unbuffered), so a killed process loses only the chunk in progress. What the writer keeps in
RAM grows per chunk, not per message: the chunk index of the summary section (about 2 kB per
chunk with its message-index offsets), so about one chunk a second in a real-time run. Topics:

``/can/frames``      every CAN frame, both directions: id, dlc, data (base64), direction, timestamp
                     (registered with the first frame: a sim log has none).
``/can/<Message>``   one topic per decoded flexlink message (physical signal values; schema from
                     the DBC with units and value names, ``hil.logs.schemas``).
anything else        registered by the writer with its schema (``/plant/truth``, ``/timing``:
                     ``hil.logs.schemas``), or on the fly by ``log`` with a schema inferred from
                     the first payload.

Every file carries the metadata record ``flexlink`` (package and protocol version, Python,
creation time) and the DBC as an attachment. ``RunLog`` is a context manager; together with
``sigterm_as_exit`` a Ctrl-C or SIGTERM unwinds the ``with`` block and finalises the file.
``read_run`` reads a finalised or truncated (SIGKILLed) file back, ``RunScan`` streams one.
"""

from __future__ import annotations

import base64
import io
import itertools
import json
import math
import platform
import signal
import struct
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import can
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Footer, Message, MessageIndex, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from hil.can.protocol import DBC_PATH, PROTOCOL_VERSION, DecodedFrame
from hil.logs.schemas import DIRECTIONS, can_frame_schema, decoded_schema

MCAP_MAGIC = b"\x89MCAP0\r\n"
"""The 8 bytes every MCAP file starts (and a finalised one ends) with."""
CAN_FRAMES_TOPIC = "/can/frames"
DECODED_TOPIC_PREFIX = "/can/"
CHUNK_SIZE_BYTES = 1 << 20
FLUSH_INTERVAL_S = 1.0
Direction = str  # "rx" or "tx"

_compact_json = json.JSONEncoder(separators=(",", ":")).encode
"""``json.dumps(payload, separators=(",", ":"))`` without building an encoder per message (the same text)."""
_JSON_TYPES: tuple[tuple[type, str], ...] = (
    (bool, "boolean"), (int, "integer"), (float, "number"), (str, "string"),
    (list, "array"), (tuple, "array"), (dict, "object"),
)


@cache
def package_version() -> str:
    """The installed flexlink version, or ``"unknown"`` when it is not installed."""
    try:
        return version("flexlink")
    except PackageNotFoundError:
        return "unknown"


def infer_schema(title: str, payload: Mapping[str, Any]) -> dict[str, Any]:
    """A flat JSON schema describing ``payload``'s keys and value types."""
    properties = {}
    for key, value in payload.items():
        kind = next((name for typ, name in _JSON_TYPES if isinstance(value, typ)), None)
        properties[key] = {"type": kind} if kind else {}
    return {"title": title, "type": "object", "properties": properties}


class LogObserver(Protocol):
    """What sees a ``RunLog``'s messages as they are written, in file order."""

    def message(self, topic: str, log_time_ns: int, payload: Mapping[str, Any]) -> None:
        """A message on any topic but ``/can/frames`` (the payload as given: its JSON reads back equal)."""

    def frame(self, log_time_ns: int) -> None:
        """A message on ``/can/frames``."""


class RunLog:
    """The MCAP writer of one run (see the module docstring)."""

    def __init__(self, path: str | Path, *, chunk_size_bytes: int = CHUNK_SIZE_BYTES,
                 flush_interval_s: float = FLUSH_INTERVAL_S) -> None:
        if chunk_size_bytes <= 0 or flush_interval_s <= 0:
            raise ValueError(f"chunk_size_bytes = {chunk_size_bytes!r} and flush_interval_s = "
                             f"{flush_interval_s!r} must be positive")
        self.path = Path(path)
        self.flush_interval_s = flush_interval_s
        self._file = _WriteThroughFile(self.path)
        self._writer = Writer(self._file, chunk_size=chunk_size_bytes, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"flexlink {package_version()}")
        self._channels: dict[str, int] = {}
        self._last_flush_s = time.monotonic()
        self._closed = False
        self._add_message = _message_appender(self._writer)
        self._add_messages = _block_appender(self._writer, self._add_message)
        self._plain = type(self).log is RunLog.log
        """A subclass that overrides ``log`` (``hil.rig.live_server.LiveRunLog``) sees every payload as a dict."""
        self.metadata: dict[str, dict[str, str]] = {}
        """Every metadata record written, as the file holds it (values as JSON text)."""
        self.observer: LogObserver | None = None
        """Sees every message as it is written (``hil.logs.digest.LiveDigest``: the report without reading the file back)."""
        self.add_metadata("flexlink", {
            "package_version": package_version(), "protocol_version": PROTOCOL_VERSION,
            "python": platform.python_version(),
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        })
        self.add_attachment(DBC_PATH.name, DBC_PATH.read_bytes(), media_type="text/plain")

    @property
    def closed(self) -> bool:
        """True once ``close`` wrote the summary and footer."""
        return self._closed

    @property
    def topics(self) -> tuple[str, ...]:
        """The topics registered so far."""
        return tuple(self._channels)

    def register_topic(self, topic: str, schema: Mapping[str, Any]) -> None:
        """Register ``topic`` with a JSON ``schema`` (``ValueError`` if already registered)."""
        if topic in self._channels:
            raise ValueError(f"topic {topic!r} is already registered")
        title = str(schema.get("title", topic))
        with _Records.writing():
            schema_id = self._writer.register_schema(title, "jsonschema", json.dumps(schema).encode())
            self._channels[topic] = self._writer.register_channel(topic, "json", schema_id)

    def log(self, topic: str, payload: Mapping[str, Any], log_time_ns: int | None = None) -> None:
        """Write one JSON message; an unknown ``topic`` is registered with an inferred schema."""
        if self._closed:
            raise ValueError(f"RunLog {self.path} is closed")
        if topic not in self._channels:
            self.register_topic(topic, infer_schema(topic, payload))
        now_ns = time.time_ns() if log_time_ns is None else log_time_ns
        self._write(self._channels[topic], _compact_json(payload).encode(), now_ns)
        if self.observer is not None and topic != CAN_FRAMES_TOPIC:  # a frame: log_can tells it
            self.observer.message(topic, now_ns, payload)

    def _write(self, channel_id: int, data: bytes, log_time_ns: int) -> None:
        """One message record (log and publish time ``log_time_ns``), between two signals (``_Records``)."""
        with _WRITING:
            self._add_message(channel_id, log_time_ns, data)
            if time.monotonic() - self._last_flush_s >= self.flush_interval_s:
                self.flush()

    def register_frames(self) -> None:
        """Register ``/can/frames`` unless it is."""
        if CAN_FRAMES_TOPIC not in self._channels:
            self.register_topic(CAN_FRAMES_TOPIC, can_frame_schema())

    def log_can(self, frame: can.Message, direction: Direction) -> None:
        """Log a CAN frame on ``/can/frames``; log time is the frame timestamp (or now if 0)."""
        if direction not in DIRECTIONS:
            raise ValueError(f"direction = {direction!r}; allowed {DIRECTIONS}")
        self.register_frames()
        timestamp_s = frame.timestamp
        data = base64.b64encode(bytes(frame.data)).decode("ascii")
        t_ns = frame_time_ns(timestamp_s)
        if self._plain and not self._closed and type(timestamp_s) is float and math.isfinite(timestamp_s):
            # the JSON json.dumps gives for this dict (its keys in this order; a finite float is its repr)
            text = (f'{{"id":{int(frame.arbitration_id)},"extended":{"true" if frame.is_extended_id else "false"},'
                    f'"dlc":{int(frame.dlc)},"data":"{data}","direction":"{direction}","timestamp_s":{timestamp_s!r}}}')
            self._write(self._channels[CAN_FRAMES_TOPIC], text.encode(), t_ns)
        else:
            self.log(CAN_FRAMES_TOPIC, {
                "id": frame.arbitration_id, "extended": frame.is_extended_id, "dlc": frame.dlc,
                "data": data, "direction": direction, "timestamp_s": timestamp_s,
            }, t_ns)
        if self.observer is not None:
            self.observer.frame(t_ns)

    def log_decoded(self, frame: DecodedFrame, direction: Direction) -> None:
        """Log a decoded flexlink message on ``/can/<name>`` with physical signal values.

        A NaN or infinite float is logged as null (JSON has no such number), and the names of the
        signals outside their value table or not finite are listed in ``out_of_range``.
        """
        topic = self.decoded_topic(frame.name)
        self.log(topic, decoded_payload(frame, direction), frame_time_ns(frame.timestamp_s))

    def decoded_topic(self, name: str) -> str:
        """``/can/<name>``, registered with its DBC schema if it is not yet."""
        topic = DECODED_TOPIC_PREFIX + name
        if topic not in self._channels:
            self.register_topic(topic, decoded_schema(name))
        return topic

    @property
    def plain(self) -> bool:
        """True when ``log`` is this class's own (``write_block`` writes what it would; a ``LiveRunLog`` is not)."""
        return self._plain

    def write_block(self, messages: Iterable[tuple[str, int, bytes, Mapping[str, Any] | None]]) -> None:
        """Write prepared messages in order, as ``log`` or ``log_can`` of each in turn would (one flush check at the
        end): ``(topic, log_time_ns, data, payload)`` each, the topic registered, ``data`` the compact JSON of
        ``payload`` that ``log`` writes (the ``_compact_json`` text); ``payload`` None for a ``/can/frames`` record
        (``data`` what ``log_can`` writes). A signal meanwhile raises after the block (``_Records``)."""
        if self._closed:
            raise ValueError(f"RunLog {self.path} is closed")
        messages = list(messages)
        channels, observer = self._channels, self.observer
        with _WRITING:
            self._add_messages([(channels[topic], log_time_ns, data) for topic, log_time_ns, data, _ in messages])
            if observer is not None:
                for topic, log_time_ns, _, payload in messages:
                    if payload is None:
                        observer.frame(log_time_ns)
                    else:
                        observer.message(topic, log_time_ns, payload)
            if time.monotonic() - self._last_flush_s >= self.flush_interval_s:
                self.flush()

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """A metadata record; non-string values are stored as JSON text."""
        record = {k: v if isinstance(v, str) else json.dumps(v) for k, v in values.items()}
        with _Records.writing():
            self._writer.add_metadata(name, record)
        self.metadata[name] = record

    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """An attachment (a file's bytes) stamped with the current time."""
        now_ns = time.time_ns()
        with _Records.writing():
            self._writer.add_attachment(create_time=now_ns, log_time=now_ns, name=name, media_type=media_type,
                                        data=data)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything written so far to the kernel."""
        with _Records.writing():
            self._writer.flush()
        self._last_flush_s = time.monotonic()

    def close(self) -> None:
        """Write the summary and footer and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            with _Records.writing():
                self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _WriteThroughFile:
    """A file that hands every write to the kernel at once, so a SIGKILL loses no written record.

    (The mcap ``Writer`` would wrap a raw file in its own ``BufferedWriter``, which it never
    flushes on ``finish``; this object offers only what the writer uses.)
    """

    def __init__(self, path: Path) -> None:
        self._path = path
        self._raw = open(path, "wb", buffering=0)  # noqa: SIM115 - closed by close()

    def write(self, data: bytes | bytearray | memoryview) -> int:
        """Write all of ``data``; an ``OSError`` (disk full) names the file."""
        view = memoryview(data)
        try:
            while view:
                view = view[self._raw.write(view):]
        except OSError as err:
            raise OSError(err.errno, err.strerror, str(self._path)) from None
        return len(data)

    def tell(self) -> int:
        return self._raw.tell()

    def flush(self) -> None:
        """Nothing is buffered here."""

    def close(self) -> None:
        self._raw.close()


def decoded_payload(frame: DecodedFrame, direction: Direction) -> dict[str, Any]:
    """The ``/can/<Message>`` payload of ``frame`` (``RunLog.log_decoded``)."""
    values = {k: v if not isinstance(v, float) or math.isfinite(v) else None for k, v in frame.physical().items()}
    payload = {"direction": direction, "timestamp_s": frame.timestamp_s, **values}
    if frame.out_of_range:
        payload["out_of_range"] = list(frame.out_of_range)
    return payload


def compact_json(payload: Mapping[str, Any]) -> bytes:
    """The JSON bytes ``RunLog.log`` writes of ``payload``."""
    return _compact_json(payload).encode()


def frame_time_ns(timestamp_s: float) -> int:
    """The log time [ns] of a frame stamped ``timestamp_s`` [s since the epoch]; now when it has no stamp (0)."""
    return round(timestamp_s * 1e9) if timestamp_s > 0 else time.time_ns()


class _Terminated(SystemExit):
    """Raised by the SIGTERM handler of ``sigterm_as_exit``."""


class _Records:
    """Signals raise between two records, never inside one: a ``SystemExit`` or ``KeyboardInterrupt``
    raised in the middle of the mcap ``Writer``'s bookkeeping counted a message in the summary's
    statistics that no chunk held (the file then read back one message short of its own count)."""

    depth = 0
    deferred: BaseException | None = None

    @classmethod
    def writing(cls) -> _Writing:
        """Around one writer call; a signal that came meanwhile raises at its end."""
        return _WRITING

    @classmethod
    def raise_between(cls, error: BaseException) -> None:
        """Raise ``error`` now, or after the record being written."""
        if cls.depth:
            cls.deferred = error
        else:
            raise error


class _Writing:
    """``_Records.writing()``: a plain context manager object (a generator-based one cost more than the record)."""

    def __enter__(self) -> None:
        _Records.depth += 1

    def __exit__(self, *exc: object) -> None:
        _Records.depth -= 1
        if _Records.depth == 0 and _Records.deferred is not None:
            error, _Records.deferred = _Records.deferred, None
            raise error


_WRITING = _Writing()

_MESSAGE_RECORD = struct.Struct("<BQHIQQ")
"""An MCAP Message record's opcode, length, channel id, sequence, log time and publish time (the data follows)."""
_MESSAGE_OPCODE = 0x05
_MESSAGE_FIELDS_BYTES = 22


_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")
"""A MessageIndex record's opcode, length, channel id and the length of its (log time, offset) pairs."""


class _MessageIndex(MessageIndex):
    """mcap's ``MessageIndex``, written with one pack of its pairs instead of a call per number (the same bytes)."""

    def write(self, stream: Any) -> None:
        pairs = len(self.records)
        stream.write(_MESSAGE_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + 16 * pairs, self.channel_id, 16 * pairs))
        stream.write(struct.pack(f"<{2 * pairs}Q", *itertools.chain.from_iterable(self.records)))


def _message_appender(writer: Writer) -> Callable[[int, int, bytes], None]:
    """``add(channel_id, log_time_ns, data)``: what ``writer.add_message`` does to a chunked writer (statistics,
    the chunk's message index and time range, the record in the chunk, a full chunk finished), without the
    ``Message`` object and the field-by-field record building that cost most of it; the same bytes.
    A writer of another mcap version than this was written against (1.x: its private chunk builder and
    statistics) gets its own ``add_message``."""
    statistics = getattr(writer, "_Writer__statistics", None)
    chunk = getattr(writer, "_Writer__chunk_builder", None)
    finish_full = getattr(writer, "_Writer__maybe_finalize_chunk", None)
    if None in (statistics, chunk, finish_full) or not hasattr(getattr(chunk, "record_writer", None), "_buffer") \
            or not hasattr(chunk, "message_indices"):
        return lambda channel_id, t_ns, data: writer.add_message(channel_id, log_time=t_ns, data=data, publish_time=t_ns)
    counts = statistics.channel_message_counts
    pack = _MESSAGE_RECORD.pack

    def add(channel_id: int, t_ns: int, data: bytes) -> None:
        if statistics.message_count == 0:
            statistics.message_start_time = t_ns
        elif t_ns < statistics.message_start_time:
            statistics.message_start_time = t_ns
        if t_ns > statistics.message_end_time:
            statistics.message_end_time = t_ns
        counts[channel_id] += 1
        statistics.message_count += 1
        if chunk.num_messages == 0:
            chunk.message_start_time = t_ns
        elif t_ns < chunk.message_start_time:
            chunk.message_start_time = t_ns
        if t_ns > chunk.message_end_time:
            chunk.message_end_time = t_ns
        buffer = chunk.record_writer._buffer
        index = chunk.message_indices.get(channel_id)
        if not index:
            index = chunk.message_indices[channel_id] = _MessageIndex(channel_id=channel_id, records=[])
        index.records.append((t_ns, buffer.tell()))
        chunk.num_messages += 1
        buffer.write(pack(_MESSAGE_OPCODE, _MESSAGE_FIELDS_BYTES + len(data), channel_id, 0, t_ns, t_ns))
        buffer.write(data)
        finish_full()

    return add


def _block_appender(writer: Writer, add_one: Callable[[int, int, bytes], None]) \
        -> Callable[[list[tuple[int, int, bytes]]], None]:
    """``add([(channel_id, log_time_ns, data), ...])``: ``_message_appender``'s ``add`` of each in turn, the chunk
    written in one piece and the statistics counted once: the same records, message indexes and statistics, except
    that a chunk that filled is finished after the block (chunks may exceed ``chunk_size`` by a block)."""
    statistics = getattr(writer, "_Writer__statistics", None)
    chunk = getattr(writer, "_Writer__chunk_builder", None)
    finish_full = getattr(writer, "_Writer__maybe_finalize_chunk", None)
    if None in (statistics, chunk, finish_full) or not hasattr(getattr(chunk, "record_writer", None), "_buffer") \
            or not hasattr(chunk, "message_indices"):
        return lambda messages: [add_one(*message) for message in messages] and None
    counts = statistics.channel_message_counts
    pack = _MESSAGE_RECORD.pack

    def add(messages: list[tuple[int, int, bytes]]) -> None:
        if not messages:
            return
        times = [t_ns for _, t_ns, _ in messages]
        low, high = min(times), max(times)
        if statistics.message_count == 0 or low < statistics.message_start_time:
            statistics.message_start_time = low
        statistics.message_end_time = max(statistics.message_end_time, high)
        statistics.message_count += len(messages)
        if chunk.num_messages == 0 or low < chunk.message_start_time:
            chunk.message_start_time = low
        chunk.message_end_time = max(chunk.message_end_time, high)
        chunk.num_messages += len(messages)
        buffer, indices = chunk.record_writer._buffer, chunk.message_indices
        offset, parts = buffer.tell(), []
        for channel_id, t_ns, data in messages:
            counts[channel_id] += 1
            index = indices.get(channel_id)
            if not index:
                index = indices[channel_id] = _MessageIndex(channel_id=channel_id, records=[])
            index.records.append((t_ns, offset))
            parts.append(pack(_MESSAGE_OPCODE, _MESSAGE_FIELDS_BYTES + len(data), channel_id, 0, t_ns, t_ns))
            parts.append(data)
            offset += _MESSAGE_RECORD.size + len(data)
        buffer.write(b"".join(parts))
        finish_full()

    return add


@contextmanager
def sigterm_as_exit() -> Iterator[None]:
    """Within the block, SIGTERM raises ``SystemExit(143)`` so ``with RunLog(...)`` closes the file, and
    Ctrl-C (SIGINT, when Python's default handler has it) raises ``KeyboardInterrupt``; both between two
    records a ``RunLog`` writes, never inside one. Use from the main thread:
    ``with RunLog(path) as log, sigterm_as_exit(): ...``. The previous handlers are restored.
    """

    def on_term(signum: int, _frame: object) -> None:
        _Records.raise_between(_Terminated(128 + signum))

    def on_int(_signum: int, _frame: object) -> None:
        _Records.raise_between(KeyboardInterrupt())

    previous_term = signal.signal(signal.SIGTERM, on_term)
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, on_int)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous_term)
        if previous_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, previous_int)


class LoggedMessage(NamedTuple):
    """One message read back: its log time and its decoded JSON payload."""

    log_time_ns: int
    data: dict[str, Any]


@dataclass
class RunData:
    """A run log read back: messages per topic, metadata, attachments, and whether it is complete."""

    messages: dict[str, list[LoggedMessage]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    complete: bool = False


class RunScan:
    """One sequential pass over a run log that keeps nothing per message (``build_report`` of long runs).

    Iterating yields ``(topic, log_time_ns, payload)`` in file order; once the iteration ends,
    ``metadata``, ``attachments`` and ``complete`` hold what the file had (a truncated file ends the
    iteration at its last complete record, ``complete`` False). ``topics`` lists every channel seen.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.topics: list[str] = []
        self.complete = False

    def __iter__(self) -> Iterator[tuple[str, int, dict[str, Any]]]:
        channels: dict[int, str] = {}
        with open(self.path, "rb") as stream:
            try:
                for record in StreamReader(stream, emit_chunks=True).records:
                    if isinstance(record, Chunk):
                        yield from self._chunk_messages(record, channels)
                    elif isinstance(record, Message):
                        yield channels[record.channel_id], record.log_time, json.loads(record.data)
                    elif isinstance(record, Channel):
                        self._channel(record, channels)
                    elif isinstance(record, Metadata):
                        self.metadata[record.name] = dict(record.metadata)
                    elif isinstance(record, Attachment):
                        self.attachments[record.name] = bytes(record.data)
                    elif isinstance(record, Footer):
                        self.complete = True
            except (McapError, struct.error):  # a record cut short: EndOfFile, or struct.error in mcap's readers
                self.complete = False

    def _channel(self, record: Channel, channels: dict[int, str]) -> None:
        channels[record.id] = record.topic
        if record.topic not in self.topics:
            self.topics.append(record.topic)

    def _chunk_messages(self, chunk: Chunk, channels: dict[int, str]) -> Iterator[tuple[str, int, dict[str, Any]]]:
        """The messages of one chunk in order, its channels registered on the way: the records read in place
        from the decompressed bytes (what mcap's ``breakup_chunk`` yields, without a record object per message)."""
        data = _chunk_bytes(chunk)
        offset, end = 0, len(data)
        while offset < end:
            opcode, length = _RECORD_HEAD.unpack_from(data, offset)
            body = offset + _RECORD_HEAD.size
            offset = body + length
            if opcode == _MESSAGE_OPCODE:
                channel_id, _, log_time = _MESSAGE_HEAD.unpack_from(data, body)
                yield channels[channel_id], log_time, json.loads(data[body + _MESSAGE_FIELDS_BYTES:offset])
            elif opcode == Opcode.CHANNEL:
                self._channel(Channel.read(ReadDataStream(io.BytesIO(data[body:offset]))), channels)


_RECORD_HEAD = struct.Struct("<BQ")
"""Every MCAP record's opcode and length."""
_MESSAGE_HEAD = struct.Struct("<HIQ")
"""A Message record's channel id, sequence and log time."""


def _chunk_bytes(chunk: Chunk) -> bytes:
    """A chunk's records, decompressed as mcap's reader does it."""
    if chunk.compression == "zstd":
        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    if chunk.compression:  # RunLog writes zstd; lz4 is not installed
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    return bytes(chunk.data)


def read_run(path: str | Path) -> RunData:
    """Read a whole run log into RAM, each topic in log-time order; a truncated file yields what its
    complete chunks hold (``RunScan`` reads one without keeping the messages)."""
    scan = RunScan(path)
    run = RunData()
    for topic, log_time_ns, payload in scan:
        run.messages.setdefault(topic, []).append(LoggedMessage(log_time_ns, payload))
    for topic in scan.topics:
        run.messages.setdefault(topic, [])
    run.metadata, run.attachments, run.complete = scan.metadata, scan.attachments, scan.complete
    for topic_messages in run.messages.values():
        topic_messages.sort(key=lambda m: m.log_time_ns)
    return run


def starts_as_mcap(path: str | Path) -> bool:
    """``path`` starts with the MCAP magic, or with the start of it (a file cut inside its first 8 bytes)."""
    with open(path, "rb") as stream:
        head = stream.read(len(MCAP_MAGIC))
    return MCAP_MAGIC.startswith(head)


def cut_note(path: str | Path) -> str:
    """``<path>: the file is cut (it ends after N bytes, without its summary and footer)`` for an error message."""
    return f"{path}: the file is cut (it ends after {Path(path).stat().st_size} bytes, without its summary and footer)"


def logged_frames(run: RunData) -> list[tuple[can.Message, Direction]]:
    """The frames of ``/can/frames`` as ``can.Message`` with their direction, in log-time order."""
    return [(frame_of(m.data), m.data["direction"]) for m in run.messages.get(CAN_FRAMES_TOPIC, [])]


def frame_of(record: Mapping[str, Any]) -> can.Message:
    """One ``/can/frames`` record as a ``can.Message`` (timestamp: the frame's, in seconds)."""
    return can.Message(arbitration_id=record["id"], is_extended_id=bool(record.get("extended", False)),
                       dlc=record["dlc"], data=frame_data(record), timestamp=record["timestamp_s"])


def frame_data(record: Mapping[str, Any]) -> bytes:
    """The payload bytes of one ``/can/frames`` record (base64 in the log)."""
    return base64.b64decode(record["data"])
