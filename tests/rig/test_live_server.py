"""The live view: a Foxglove-protocol client (written here against the ws-protocol spec, not the SDK)
connects to a running rig, gets the MCAP's channels with their schemas and receives its messages."""

from __future__ import annotations

import json
import time

import pytest
from mcap.reader import make_reader

from hil.logs.mcap_log import read_run
from hil.logs.schemas import PLANT_TRUTH_SCHEMA, PLANT_TRUTH_TOPIC
from foxglove_client import FoxgloveClient
from hil.rig.live_server import LiveRunLog, LiveServer, parse_live_address, rig_topics
from hil.rig.run import run_hil
from hil.rig.scenario import scenario_from_dict, with_overrides

def mcap_schemas(path) -> dict[str, dict]:
    """Each topic's JSON schema as the MCAP file's summary holds it (read with the mcap package)."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    return {c.topic: json.loads(summary.schemas[c.schema_id].data) for c in summary.channels.values()}


@pytest.fixture
def server():
    live = LiveServer("127.0.0.1", 0)
    yield live
    live.close()


@pytest.mark.parametrize("text", ["8765", "localhost", ":8765", "host:port", "host:70000"])
def test_a_bad_address_names_the_flag_and_the_form(text):
    with pytest.raises(ValueError, match=r"--live .* allowed HOST:PORT with PORT 0\.\.65535"):
        parse_live_address(text)


def test_an_address_splits_into_host_and_port():
    assert parse_live_address("127.0.0.1:8765") == ("127.0.0.1", 8765)
    assert parse_live_address("[::1]:0") == ("::1", 0)


def test_a_client_gets_the_logs_channels_schemas_messages_and_time(server, tmp_path):
    client = FoxgloveClient(server.url)
    client.start()
    with LiveRunLog(tmp_path / "run.mcap", server) as log:
        log.register_topic(PLANT_TRUTH_TOPIC, PLANT_TRUTH_SCHEMA)
        assert client.subscribed.wait(5.0)
        time.sleep(0.2)  # the subscription reaches the server
        sent = [{"sample": k, "time_s": k * 0.008, "hub_rad": 0.001 * k} for k in range(50)]
        for k, payload in enumerate(sent):
            log.log(PLANT_TRUTH_TOPIC, payload, 1_000_000_000 + k * 8_000_000)
        log.log("/notes", {"text": "an inferred schema"}, 2_000_000_000)
        deadline = time.monotonic() + 5.0
        while len(client.messages.get(PLANT_TRUTH_TOPIC, [])) < len(sent) and time.monotonic() < deadline:
            time.sleep(0.05)
    client.stop.set()
    client.join(5.0)
    assert client.server_info["capabilities"] == ["time"]
    assert client.server_info["supportedEncodings"] == ["json"]
    recorded = read_run(tmp_path / "run.mcap")
    by_topic = {c["topic"]: c for c in client.channels.values()}
    assert json.loads(by_topic[PLANT_TRUTH_TOPIC]["schema"]) == mcap_schemas(tmp_path / "run.mcap")[PLANT_TRUTH_TOPIC]
    assert by_topic[PLANT_TRUTH_TOPIC]["encoding"] == "json"
    assert "/notes" in by_topic
    received = client.messages[PLANT_TRUTH_TOPIC]
    assert [p for _, p in received] == [m.data for m in recorded.messages[PLANT_TRUTH_TOPIC]] == sent
    assert [t for t, _ in received] == [m.log_time_ns for m in recorded.messages[PLANT_TRUTH_TOPIC]]
    assert client.times_ns and set(client.times_ns) <= {t for t, _ in received}


RUN = {"name": "live", "controller": "fixed", "pass": {"require_converged": False}, "plant": {"seed": 3}}


def _run_with_viewer(server, tmp_path, timing, duration_s, reading=True):
    client = FoxgloveClient(server.url, read=reading)
    client.start()
    scenario = scenario_from_dict(with_overrides(RUN | {"timing": timing, "duration_s": duration_s}))
    result = run_hil(scenario, f"uds:{tmp_path / 'bus.sock'}", tmp_path / "run", live=server)
    ended_s = time.monotonic()
    client.stop.set()
    client.join(5.0)
    return result, client, ended_s


def test_a_viewer_gets_every_topic_of_the_mcap_with_its_schema_and_the_samples_since_it_subscribed(server, tmp_path):
    result, client, _ = _run_with_viewer(server, tmp_path, "lockstep", 4.0)
    assert result.passed, result.summary["failures"]
    recorded = read_run(result.mcap)
    by_topic = {c["topic"]: c for c in client.channels.values()}
    assert set(by_topic) == set(rig_topics()) >= set(recorded.messages)
    schemas = mcap_schemas(result.mcap)
    for topic in recorded.messages:
        assert json.loads(by_topic[topic]["schema"]) == schemas[topic], topic
    truth = [p for _, p in client.messages[PLANT_TRUTH_TOPIC]]
    logged = [m.data for m in recorded.messages[PLANT_TRUTH_TOPIC]]
    assert len(truth) >= len(logged) // 2  # a viewer sees what was published after its subscription arrived
    assert truth == logged[len(logged) - len(truth):]
    assert server.published == sum(len(m) for m in recorded.messages.values())


@pytest.mark.slow
@pytest.mark.parametrize("reading", [True, False], ids=["reading-viewer", "stalled-viewer"])
def test_a_realtime_run_with_a_viewer_keeps_its_criteria(server, tmp_path, reading):
    result, client, ended_s = _run_with_viewer(server, tmp_path, "realtime", 6.0, reading)
    assert result.passed, result.summary["failures"]
    if reading:
        assert client.first_message_s is not None and client.first_message_s < ended_s - 2.0  # while the run went on
        assert client.times_ns == sorted(client.times_ns)
