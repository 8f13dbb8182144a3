"""A bus tap's log a block at a time: the messages ``RunLog`` writes of many frames and plant samples, built with
array operations and one string template per topic instead of a dict and a JSON encoder per message.

``log_frame_block(log, decoder, records, directions)`` logs a block of frame records (``FRAME_RECORD_DTYPE``,
in bus order) as ``RunLog.log_can`` of each frame, then as ``RunLog.log_decoded`` of each frame
``decoder.decode`` accepts, in bus order (``Decoder.decode_block``): the same messages, JSON text, log
times, topics, observer calls and decoder counters as the frame-by-frame tap. ``log_step_block`` logs the
plant's step-log rows as ``/plant/truth`` and ``/timing``. The JSON text is what ``json.dumps`` writes:
ints and finite floats are their ``repr``, a NaN is ``null`` (``tests/logs/test_block_log.py`` compares the
files with the frame-by-frame path's).
"""

from __future__ import annotations

import base64
import math
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from typing import Any

import numpy as np

from hil.can.protocol import RECORD_EXTENDED, RECORD_REMOTE, DecodedColumns, Decoder, codec
from hil.logs.mcap_log import CAN_FRAMES_TOPIC, RunLog, compact_json, decoded_payload
from hil.logs.schemas import PLANT_TRUTH_SCHEMA, PLANT_TRUTH_TOPIC, TIMING_SCHEMA, TIMING_TOPIC

TRUTH_KEYS = ("sample", "time_s", "reference_rad", "tip_rad", "hub_rad", "torque_q15", "applied_torque_nm", "watchdog")
TIMING_KEYS = ("sample", "lateness_s", "roundtrip_s", "answered")
_FRAME_TEXT = '{"id":%d,"extended":%s,"dlc":%d,"data":"%s","direction":"%s","timestamp_s":%r}'
"""``RunLog.log_can``'s text of one frame."""

Message = tuple[str, int, bytes, Mapping[str, Any] | None]
"""What ``RunLog.write_block`` takes: topic, log time [ns], JSON bytes, payload (None: a frame)."""


def frame_times_ns(timestamp_s: np.ndarray) -> list[int]:
    """``frame_time_ns`` of positive finite timestamps [s]: ``round(t * 1e9)`` (half to even, as ``round``)."""
    return np.rint(timestamp_s * 1e9).astype(np.int64).tolist()


def loggable(records: np.ndarray) -> bool:
    """True when every record's timestamp is positive and finite (``log_can`` stamps the others with the time now)."""
    stamps = records["timestamp_s"]
    return bool(np.isfinite(stamps).all() and (stamps > 0).all())


def frame_messages(records: np.ndarray, directions: Sequence[str]) -> list[Message]:
    """The ``/can/frames`` messages of ``records`` (``loggable``), in order."""
    blob = records["data"].tobytes()
    flags, dlcs = records["flags"].tolist(), records["dlc"].tolist()
    stamps = records["timestamp_s"].tolist()
    encode = base64.b64encode
    return [(CAN_FRAMES_TOPIC, t_ns, (_FRAME_TEXT % (
        frame_id, "true" if flag & RECORD_EXTENDED else "false", dlc,
        encode(blob[8 * k: 8 * k + (0 if flag & RECORD_REMOTE else dlc)]).decode("ascii"), direction, stamp)).encode(),
        None) for k, (frame_id, flag, dlc, stamp, direction, t_ns) in enumerate(zip(
            records["arbitration_id"].tolist(), flags, dlcs, stamps, directions, frame_times_ns(records["timestamp_s"])))]


@cache
def _decoded_template(name: str) -> tuple[str, tuple[str, ...]]:
    """The JSON template and payload keys of ``/can/<name>`` (``decoded_payload`` of a frame in range)."""
    signals = tuple(spec.name for spec in codec(name).columns)
    return '{"direction":"%s","timestamp_s":%r' + "".join(f',"{signal}":%r' for signal in signals) + "}", \
        ("direction", "timestamp_s", *signals)


def decoded_messages(columns: DecodedColumns, topic: str, directions: Sequence[str],
                     payloads: bool) -> list[tuple[int, Message]]:
    """``(position in the block, message)`` of each frame of ``columns`` on ``topic``; ``payloads``: with the
    payload dict the observer sees (else an empty one)."""
    template, keys = _decoded_template(columns.name)
    rows = zip([directions[k] for k in columns.index.tolist()], columns.timestamp_s.tolist(),
               *(column.tolist() for column in columns.physical().values()))
    times = frame_times_ns(columns.timestamp_s)
    return [(k, (topic, t_ns, (template % row).encode(), dict(zip(keys, row)) if payloads else _NO_PAYLOAD))
            for k, t_ns, row in zip(columns.index.tolist(), times, rows)]


_NO_PAYLOAD: Mapping[str, Any] = {}


def log_frame_block(log: RunLog, decoder: Decoder, records: np.ndarray, directions: Sequence[str],
                    on_torque: Callable[[Mapping[str, int]], None] | None = None) -> None:
    """Log ``records`` (``loggable``; see the module docstring); ``on_torque`` gets each accepted TorqueCommand's
    raw signals in bus order."""
    log.register_frames()
    columns, frames = decoder.decode_block(records)
    payloads = log.observer is not None
    decoded: list[tuple[int, Message]] = []
    for group in columns:
        decoded += decoded_messages(group, "/can/" + group.name, directions, payloads)
    for k, frame in frames:
        payload = decoded_payload(frame, directions[k])
        decoded.append((k, ("/can/" + frame.name, frame_times_ns(np.array([frame.timestamp_s]))[0],
                            compact_json(payload), payload)))
    decoded.sort(key=lambda item: item[0])
    for name in dict.fromkeys(message[0].removeprefix("/can/") for _, message in decoded):
        log.decoded_topic(name)  # registered in bus order of their first frame, as the frame-by-frame tap does
    log.write_block(frame_messages(records, directions) + [message for _, message in decoded])
    if on_torque is not None:
        _torque_signals(columns, frames, on_torque)


def _torque_signals(columns: list[DecodedColumns], frames: list, on_torque: Callable[[Mapping[str, int]], None]) -> None:
    """Each accepted TorqueCommand's raw signals to ``on_torque``, in bus order."""
    rows = [(k, frame.signals) for k, frame in frames if frame.name == "TorqueCommand"]
    for group in columns:
        if group.name == "TorqueCommand":
            names = tuple(group.raw)
            rows += [(k, dict(zip(names, values))) for k, values in
                     zip(group.index.tolist(), zip(*(column.tolist() for column in group.raw.values())))]
    rows.sort(key=lambda item: item[0])
    for _, signals in rows:
        on_torque(signals)


def _json_values(column: np.ndarray) -> tuple[list[str], list[Any]]:
    """A step-log column as JSON tokens and as the payload's values (NaN: ``null`` / None)."""
    values = column.tolist()
    if column.dtype.kind == "b":
        return ["true" if v else "false" for v in values], values
    if column.dtype.kind == "f":
        if not np.isfinite(column).all():
            values = [None if math.isnan(v) else v for v in values]
            return [compact_json({"v": v})[5:-1].decode() for v in values], values
        return [repr(v) for v in values], values
    return [repr(v) for v in values], values


def log_step_block(log: RunLog, steps: np.ndarray) -> None:
    """``/plant/truth`` and ``/timing`` of the step-log rows ``steps`` (``hil.nodes.step_log.STEP_DTYPE``), as
    ``hil.rig.tap.log_plant_steps`` of each row: the topics registered with the first row."""
    if not len(steps):
        return
    if PLANT_TRUTH_TOPIC not in log.topics:
        log.register_topic(PLANT_TRUTH_TOPIC, PLANT_TRUTH_SCHEMA)
        log.register_topic(TIMING_TOPIC, TIMING_SCHEMA)
    columns = {name: _json_values(steps[name]) for name in dict.fromkeys(TRUTH_KEYS + TIMING_KEYS)}
    times = [round(wall_s * 1e9) for wall_s in steps["wall_s"].tolist()]
    messages: list[list[Message]] = []
    for topic, keys in ((PLANT_TRUTH_TOPIC, TRUTH_KEYS), (TIMING_TOPIC, TIMING_KEYS)):
        template = "{" + ",".join(f'"{key}":%s' for key in keys) + "}"
        texts = [template % row for row in zip(*(columns[key][0] for key in keys))]
        if log.observer is None:
            payloads = [_NO_PAYLOAD] * len(texts)
        else:
            payloads = [dict(zip(keys, row)) for row in zip(*(columns[key][1] for key in keys))]
        messages.append([(topic, t_ns, text.encode(), payload) for t_ns, text, payload in zip(times, texts, payloads)])
    truth, timing = messages
    log.write_block([message for pair in zip(truth, timing) for message in pair])
