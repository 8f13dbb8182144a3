"""``hil.logs.digest``: one streamed pass keeps what ``read_run`` (every message in RAM) would give."""

from collections import Counter

import numpy as np

from hil.logs.digest import TRUTH_COLUMNS, Columns, StateChanges, digest_run, frame_fallback, node_id_of
from hil.logs.mcap_log import read_run
from hil.logs.report import metadata_values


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
