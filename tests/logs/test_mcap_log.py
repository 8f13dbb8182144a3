"""MCAP run logs: content, schemas, metadata, and survival of Ctrl-C, SIGTERM and SIGKILL."""

from __future__ import annotations

import base64
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import MessageIndex
from mcap.stream_reader import StreamReader

from hil.can.protocol import DBC_PATH, PROTOCOL_VERSION, Decoder, Encoder
from hil.logs.mcap_log import CAN_FRAMES_TOPIC, RunLog, compact_json, infer_schema, read_run, sigterm_as_exit

WRITER = """
import sys, time
from hil.logs.mcap_log import RunLog, sigterm_as_exit
with RunLog(sys.argv[1], chunk_size_bytes=2048, flush_interval_s=0.05) as log, sigterm_as_exit():
    k = 0
    while True:
        log.log("/counter", {"k": k})
        k += 1
        if k == 500:
            print("ready", flush=True)
        time.sleep(0.0005 if k > 500 else 0)
"""


def test_log_round_trip_with_schemas_metadata_and_attachment(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    enc = Encoder()
    frame = enc.encode("SensorFrame", {"encoder_counts": -42}, timestamp_s=1000.25)
    with RunLog(path) as log:
        log.log_can(frame, "tx")
        log.log_decoded(Decoder().decode(frame), "rx")
        log.log("/plant/truth", {"tip_angle_rad": 0.125, "sample": 3}, log_time_ns=5)
        log.add_metadata("config", {"period_s": 0.008, "name": "step"})
    run = read_run(path)
    assert run.complete
    can_msg = run.messages[CAN_FRAMES_TOPIC][0]
    assert can_msg.log_time_ns == 1000_250_000_000
    assert can_msg.data == {"id": 0x690, "extended": False, "dlc": 8, "data": base64.b64encode(bytes(frame.data)).decode(),
                            "direction": "tx", "timestamp_s": 1000.25}
    assert run.messages["/can/SensorFrame"][0].data["encoder_counts"] == -42
    assert run.messages["/plant/truth"] == [(5, {"tip_angle_rad": 0.125, "sample": 3})]
    assert run.metadata["config"] == {"period_s": "0.008", "name": "step"}
    assert json.loads(run.metadata["flexlink"]["protocol_version"]) == PROTOCOL_VERSION == 5
    assert run.attachments["flexlink.dbc"] == DBC_PATH.read_bytes()
    with open(path, "rb") as f:  # the official seeking reader sees the same file, summary included
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 3
        schemas = {s.name: (s.encoding, json.loads(s.data)) for s in summary.schemas.values()}
        assert schemas["/plant/truth"] == ("jsonschema", infer_schema("/plant/truth", {"tip_angle_rad": 0.1, "sample": 1}))
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}


def test_infer_schema_types() -> None:
    props = infer_schema("t", {"b": True, "i": 1, "f": 1.5, "s": "x", "l": [1], "n": None})["properties"]
    assert props == {"b": {"type": "boolean"}, "i": {"type": "integer"}, "f": {"type": "number"},
                     "s": {"type": "string"}, "l": {"type": "array"}, "n": {}}


def test_bad_use_is_refused(tmp_path: Path) -> None:
    log = RunLog(tmp_path / "r.mcap")
    with pytest.raises(ValueError, match="direction"):
        log.log_can(can.Message(arbitration_id=1), "sideways")
    log.log_can(can.Message(arbitration_id=1), "rx")
    with pytest.raises(ValueError, match="already registered"):
        log.register_topic(CAN_FRAMES_TOPIC, {})
    log.close()
    log.close()
    with pytest.raises(ValueError, match="closed"):
        log.log("/x", {})
    with pytest.raises(ValueError, match="positive"):
        RunLog(tmp_path / "s.mcap", chunk_size_bytes=0)


def run_writer_until_ready(path: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.3)
    return proc


def assert_counter_prefix(values: list[int]) -> None:
    assert len(values) >= 500 and values == list(range(len(values)))


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_ctrl_c_finalise_the_file(tmp_path: Path, signum: int) -> None:
    path = tmp_path / "run.mcap"
    proc = run_writer_until_ready(path)
    proc.send_signal(signum)
    proc.wait(10)
    run = read_run(path)
    assert run.complete
    assert_counter_prefix([m.data["k"] for m in run.messages["/counter"]])
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == len(run.messages["/counter"])


@pytest.fixture
def python_ctrl_c():
    """SIGINT with Python's own handler for the test (a node's ``StopFlag`` run in this process keeps its own)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_inside_a_record_is_raised_after_it(tmp_path: Path, signum: int, python_ctrl_c) -> None:
    """The signal lands inside the writer's call (as it did mid-bookkeeping: the summary then counted a
    message no chunk held); it is raised once the record is written, and the file holds what it counts."""
    path = tmp_path / "run.mcap"
    with pytest.raises((SystemExit, KeyboardInterrupt)):
        with RunLog(path) as log, sigterm_as_exit():
            log.log("/counter", {"k": 0})
            write = log._add_message  # the one call that puts a message record into the writer

            def interrupted_write(*args, **kwargs):
                os.kill(os.getpid(), signum)
                time.sleep(0.01)  # the handler runs here, inside the record
                write(*args, **kwargs)

            log._add_message = interrupted_write
            log.log("/counter", {"k": 1})
            log._add_message = write
            log.log("/counter", {"k": 2})  # not reached: the signal was raised after record 1
    run = read_run(path)
    assert run.complete and [m.data["k"] for m in run.messages["/counter"]] == [0, 1]
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 2


def test_sigkill_leaves_a_readable_prefix(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    proc = run_writer_until_ready(path)
    proc.kill()
    proc.wait(10)
    run = read_run(path)
    assert not run.complete
    values = [m.data["k"] for m in run.messages["/counter"]]
    assert_counter_prefix(values)
    streamed = []
    with open(path, "rb") as f:  # mcap's own non-seeking reader, stopping at the torn tail
        try:
            for _, _, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                streamed.append(json.loads(message.data)["k"])
        except McapError:
            pass
    assert streamed == values


def _frames_and_messages(log: RunLog) -> None:
    """The same records for both writers: CAN frames (the hand-formatted JSON), dicts, out-of-order log times."""
    enc = Encoder()
    for k in range(600):
        frame = enc.encode("SensorFrame", {"encoder_counts": k - 300}, timestamp_s=1000.0 + k * 0.008 + 1e-7 * k)
        log.log_can(frame, "tx" if k % 7 == 0 else "rx")
        log.log("/counter", {"k": k, "x": k / 3, "none": None, "flag": k % 2 == 0}, log_time_ns=10**12 - k)
    log.log_can(can.Message(arbitration_id=0x1ABCDEF0, is_extended_id=True, data=b"", timestamp=1001.0), "rx")


def _summary_and_messages(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        chunks = [(c.message_start_time, c.message_end_time, c.uncompressed_size, c.chunk_length,
                   sorted((channel, offset - c.chunk_start_offset) for channel, offset in c.message_index_offsets.items()))
                  for c in summary.chunk_indexes]
        messages = [(ch.topic, m.log_time, m.publish_time, m.sequence, m.data)
                    for _, ch, m in reader.iter_messages(log_time_order=False)]
    with open(path, "rb") as f:
        indexes = [(r.channel_id, r.records) for r in StreamReader(f).records if isinstance(r, MessageIndex)]
    return summary.statistics, chunks, messages + indexes


def test_the_fast_message_path_writes_what_mcaps_add_message_writes(tmp_path: Path, monkeypatch) -> None:
    """``RunLog`` puts its messages into the chunk itself (``_message_appender``); a log written through mcap's
    own ``Writer.add_message`` and ``json.dumps`` (every frame as a dict) holds the same records, statistics
    and chunk indexes."""
    fast, public = tmp_path / "fast.mcap", tmp_path / "public.mcap"
    with RunLog(fast, chunk_size_bytes=4096) as log:
        _frames_and_messages(log)
    monkeypatch.setattr("hil.logs.mcap_log._message_appender", lambda writer: lambda channel_id, t_ns, data:
                        writer.add_message(channel_id, log_time=t_ns, data=data, publish_time=t_ns))
    with RunLog(public, chunk_size_bytes=4096) as log:
        log._plain = False  # every CAN frame through log() and json.dumps
        _frames_and_messages(log)
    fast_stats, fast_chunks, fast_messages = _summary_and_messages(fast)
    public_stats, public_chunks, public_messages = _summary_and_messages(public)
    assert len(fast_chunks) > 3 and len(fast_messages) == 1201 + 2 * len(fast_chunks)
    assert fast_messages == public_messages
    assert fast_chunks == public_chunks
    assert (fast_stats.message_count, fast_stats.message_start_time, fast_stats.message_end_time,
            fast_stats.channel_message_counts, fast_stats.chunk_count) == \
           (public_stats.message_count, public_stats.message_start_time, public_stats.message_end_time,
            public_stats.channel_message_counts, public_stats.chunk_count)


def test_a_block_holds_the_records_and_statistics_of_one_message_at_a_time(tmp_path: Path) -> None:
    """``write_block`` (``_block_appender``: a block's records in one write) against ``log`` of each message: the
    same messages by the file's message indexes and in file order, the same statistics; chunks finish after a block."""
    payloads = [("/a" if k % 3 else "/b", 10**12 + 1000 * k - (k % 5), {"k": k, "x": k / 7}) for k in range(1500)]
    with RunLog(tmp_path / "one.mcap", chunk_size_bytes=4096) as log:
        for topic, t_ns, payload in payloads:
            log.log(topic, payload, t_ns)
    with RunLog(tmp_path / "block.mcap", chunk_size_bytes=4096) as log:
        for topic in ("/b", "/a"):
            log.register_topic(topic, infer_schema(topic, payloads[0][2]))
        for start in range(0, len(payloads), 97):
            log.write_block([(topic, t_ns, compact_json(payload), payload)
                             for topic, t_ns, payload in payloads[start:start + 97]])
    summaries = []
    for name in ("one.mcap", "block.mcap"):
        with open(tmp_path / name, "rb") as f:
            reader = make_reader(f)
            stats = reader.get_summary().statistics
            by_index = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages(log_time_order=True)]
            in_order = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages(log_time_order=False)]
            summaries.append((by_index, in_order, stats.message_count, stats.message_start_time,
                              stats.message_end_time, sorted(stats.channel_message_counts.values()), stats.chunk_count > 3))
    assert summaries[0] == summaries[1] and summaries[0][-1]
