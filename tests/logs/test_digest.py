"""``hil.logs.digest``: one streamed pass keeps what ``read_run`` (every message in RAM) would give."""

import dataclasses
import math
from collections import Counter

import can
import numpy as np

from hil.can.protocol import Decoder, Encoder
from hil.logs.digest import TRUTH_COLUMNS, Columns, LiveDigest, RunDigest, StateChanges, digest_run, frame_fallback, node_id_of
from hil.logs.mcap_log import RunLog, read_run
from hil.logs.report import build_report, metadata_values, report_markdown


def test_columns_keep_rows_as_float_arrays():
    columns = Columns(("a", "b"))
    for k in range(5):
        columns.append({"a": k, "b": -0.5 * k, "c": "ignored"})
    arrays = columns.arrays()
    assert len(columns) == 5 and arrays["a"].tolist() == [0, 1, 2, 3, 4] and arrays["b"][-1] == -2.0


def test_state_changes_keep_only_the_changes():
    changes = StateChanges()
    for t_s, state in [(0.0, 1), (0.1, 1), (0.2, 2), (0.3, 2), (0.4, 1)]:
        changes.add(t_s, state)
    assert changes.changes == [(0.0, 1), (0.2, 2), (0.4, 1)]


def test_a_digest_equals_the_messages_read_into_ram(hil_mcap):
    digest, run = digest_run(hil_mcap), read_run(hil_mcap)
    truth = run.messages["/plant/truth"]
    for name in TRUTH_COLUMNS:
        np.testing.assert_array_equal(digest.truth[name], [m.data[name] for m in truth])
    timing = run.messages["/timing"]
    assert digest.timing["roundtrip_s"].tolist() == [m.data["roundtrip_s"] for m in timing if m.data["roundtrip_s"] is not None]
    assert digest.per_message == {topic.removeprefix("/can/"): len(rows) for topic, rows in run.messages.items()
                                  if topic.startswith("/can/") and topic != "/can/frames"}
    assert digest.complete and digest.kind == "hil" and set(digest.topics) == set(run.messages)
    assert digest.metadata["summary"] == metadata_values(run, "summary")
    faults = Counter(int(m.data["fault_code"]) for topic in ("/can/TorqueCommand", "/can/TelemetryStatus")
                     for m in run.messages.get(topic, []) if m.data["fault_code"])
    assert digest.faults == dict(faults)
    assert node_id_of(run.metadata) == 0 and node_id_of({}) == 0


def test_the_frame_fallback_rebuilds_the_truth_within_the_wire_resolution(hil_mcap):
    digest = digest_run(hil_mcap)
    trajectory, roundtrips = frame_fallback(hil_mcap, digest.metadata["run_config"])
    n = len(trajectory["time_s"])
    assert n == len(digest.truth["time_s"])
    assert np.max(np.abs(trajectory["tip_rad"] - digest.truth["tip_rad"])) <= 0.5e-6 + 1e-12  # 1e-6 rad on the wire
    assert np.array_equal(trajectory["applied_torque_nm"], digest.truth["applied_torque_nm"])
    assert len(roundtrips) == n and np.all(roundtrips > 0)


def assert_same_digest(live: RunDigest, read: RunDigest) -> None:
    """Every field of two digests equal (arrays element by element, bit for bit)."""
    for field in dataclasses.fields(RunDigest):
        a, b = getattr(live, field.name), getattr(read, field.name)
        if isinstance(b, dict) and any(isinstance(v, np.ndarray) for v in b.values()):
            assert a.keys() == b.keys(), field.name
            for key in b:
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{field.name}[{key}]")
                assert a[key].dtype == b[key].dtype, f"{field.name}[{key}]"
        elif isinstance(b, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=field.name)
        else:
            assert a == b, field.name


def test_the_digest_gathered_by_a_hil_run_equals_the_pass_over_its_file(hil_result):
    """What ``hil run`` reports from without reading its MCAP back is what ``flexlink report`` reads from it."""
    read = digest_run(hil_result.mcap)
    assert hil_result.digest is not None and len(read.truth["time_s"]) == 250
    assert_same_digest(hil_result.digest, read)
    fast, slow = build_report(hil_result.mcap, hil_result.digest), build_report(hil_result.mcap)
    assert fast.as_dict() == slow.as_dict()
    images = {"loop": "run.loop.png", "timing": "run.timing.png"}
    assert report_markdown(fast, images) == report_markdown(slow, images)


def test_a_live_digest_follows_every_write_in_file_order(tmp_path):
    """Frames (two of each counter value with different bytes: conflicting, counted), decoded topics with a non-finite
    value (null in the file), truth rows, metadata written twice: the same digest as the file's."""
    path = tmp_path / "live.mcap"
    decoder, encoder = Decoder(0), Encoder(0)
    with RunLog(path) as log:
        log.observer = live = LiveDigest(log, decoder)
        log.add_metadata("run_config", {"node_id": 0, "scenario": "first"})
        for k in range(6):
            sensor = encoder.encode("SensorFrame", {"encoder_counts": 10 * k}, counter=k // 2, timestamp_s=100.0 + k)
            modal = encoder.encode("PlantTruthModal", {"sample_counter": k, "mode_index": 1,
                                                       "modal_coordinate": math.nan if k == 3 else 1e-3 * k},
                                   scaling=True, timestamp_s=100.0 + k)
            for frame in (sensor, modal):
                log.log_can(frame, "rx")
                if (decoded := decoder.decode(frame)) is not None:
                    log.log_decoded(decoded, "rx")
            log.log("/plant/truth", {"time_s": 0.008 * k, "reference_rad": 0.5, "hub_rad": 0.1 * k, "tip_rad": -0.1 * k,
                                     "torque_q15": 100 * k, "applied_torque_nm": 1e-3 * k}, round((100.0 + k) * 1e9))
        foreign = can.Message(arbitration_id=0x7FF, data=b"\x01", timestamp=200.0)
        log.log_can(foreign, "rx")
        assert decoder.decode(foreign) is None  # as the tap does: every logged frame through its decoder
        log.add_metadata("run_config", {"node_id": 0, "scenario": "second"})
        assert live.digest() is None  # not closed yet
        so_far = live.so_far()  # what it holds already: every truth row, not complete
        assert not so_far.complete and so_far.metadata["run_config"]["scenario"] == "second"
    read = digest_run(path)
    for name in TRUTH_COLUMNS:
        assert np.array_equal(so_far.truth[name], read.truth[name]), name
    assert read.tap_counters["foreign"] == 1 and read.tap_counters["conflicting"] == 3, read.tap_counters
    assert read.per_message == {"PlantTruthModal": 6, "SensorFrame": 3}
    assert read_run(path).messages["/can/PlantTruthModal"][3].data["modal_coordinate"] is None
    assert_same_digest(live.digest(), read)
