"""The live view of a running rig: the run's log topics served over the Foxglove WebSocket protocol.

``flexlink hil run --live [HOST:PORT]`` writes its MCAP through a ``LiveRunLog``: every topic the
``RunLog`` registers (same name, same JSON schema) is also advertised by a ``LiveServer``, and every
message it writes is also published there with the same log time, so Foxglove opens a running rig
with the layout shipped for the MCAP (``hil/logs/foxglove_layout.json``). The server time follows the
run: each ``/plant/truth`` sample's log time (the wall time the plant sent the sample) is broadcast as
the server time, so the viewer's clock is the run's.

The server is the ``foxglove-sdk`` package's (a Rust server on threads of its own). It speaks the
protocol under its current subprotocol name ``foxglove.sdk.v1``, the ``foxglove.websocket.v1``
protocol renamed (same messages: serverInfo, advertise, subscribe, binary message data and time).
Publishing never waits for a viewer: the SDK queues each client's messages (``MESSAGE_BACKLOG``
messages at most) and drops a slow client's oldest ones. The control loop does not run in this
process anyway (the plant and controller are processes of their own); the viewer costs the tap's
process the publishing only, measured by ``benchmarks/bench_live.py``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import foxglove

from hil.can.protocol import database
from hil.logs.mcap_log import CAN_FRAMES_TOPIC, DECODED_TOPIC_PREFIX, RunLog
from hil.logs.schemas import PLANT_TRUTH_SCHEMA, PLANT_TRUTH_TOPIC, TIMING_SCHEMA, TIMING_TOPIC, can_frame_schema, decoded_schema

DEFAULT_LIVE_ADDRESS = "127.0.0.1:8765"
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_BACKLOG = 4096
"""Messages queued per client before the SDK drops that client's oldest: about a second of a rig's topics."""


def parse_live_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> ``(host, port)``; a ``ValueError`` naming ``--live`` and the allowed form otherwise.

    Port 0 lets the system choose a free one (``LiveServer.port`` tells which).
    """
    host, sep, port_text = text.rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ValueError(f"--live {text!r} is not allowed; allowed HOST:PORT with PORT 0..65535, "
                         f"e.g. {DEFAULT_LIVE_ADDRESS}")
    return host.strip("[]"), int(port_text)


def rig_topics() -> dict[str, dict[str, Any]]:
    """Every topic a HIL run can log with a schema known in advance, with that schema: ``/can/frames``,
    ``/can/<Message>`` for each DBC message, ``/plant/truth`` and ``/timing``."""
    topics = {CAN_FRAMES_TOPIC: can_frame_schema()}
    topics |= {DECODED_TOPIC_PREFIX + m.name: decoded_schema(m.name) for m in database().messages}
    return topics | {PLANT_TRUTH_TOPIC: PLANT_TRUTH_SCHEMA, TIMING_TOPIC: TIMING_SCHEMA}


class LiveServer:
    """A Foxglove WebSocket server with one channel per topic, in a context of its own (no other sink).

    The rig's topics (``rig_topics``) are advertised as the server starts, before a viewer can connect
    and before any message flows, so a viewer sees the whole rig at once (a topic the run never logs
    stays empty). Measured with the SDK at 0.30: a channel advertised to a connected client and then
    followed at once by about a thousand messages, or while the client was connecting, could not be
    subscribed ("unknown channel"): what lazily registered topics would meet in a lock-step burst.
    """

    def __init__(self, host: str, port: int, name: str = "flexlink") -> None:
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context, capabilities=[foxglove.Capability.Time],
                supported_encodings=["json"], message_backlog_size=MESSAGE_BACKLOG)
        except Exception as err:  # the SDK raises its own error types for a bind failure
            raise OSError(f"--live {host}:{port}: the live view could not listen: {err}") from err
        self.host = host
        self._channels: dict[str, foxglove.Channel] = {}
        self._schemas: dict[str, dict[str, Any]] = {}
        self.published = 0
        for topic, schema in rig_topics().items():
            self.advertise(topic, schema)

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        """What a viewer opens (Foxglove: Open connection → Foxglove WebSocket)."""
        return f"ws://{self.host}:{self.port}"

    def advertise(self, topic: str, schema: Mapping[str, Any]) -> None:
        """A channel for ``topic`` with its JSON ``schema`` (title as the schema name), JSON messages."""
        self._channels[topic] = foxglove.Channel(topic, schema=dict(schema), message_encoding="json",
                                                 context=self._context)
        self._schemas[topic] = dict(schema)

    def schema_of(self, topic: str) -> dict[str, Any] | None:
        """The schema ``topic`` is advertised with (None: not advertised)."""
        return self._schemas.get(topic)

    def publish(self, topic: str, payload: Mapping[str, Any], log_time_ns: int) -> None:
        """One message on an advertised ``topic``; a ``/plant/truth`` sample also sets the server time."""
        self._channels[topic].log(json.dumps(payload, separators=(",", ":")), log_time=log_time_ns)
        self.published += 1
        if topic == PLANT_TRUTH_TOPIC:
            self._server.broadcast_time(log_time_ns)

    def close(self) -> None:
        """Stop serving (clients are disconnected)."""
        self._server.stop()


class LiveRunLog(RunLog):
    """A ``RunLog`` whose topics and messages are also served live by ``server`` (its owner closes it).

    A topic the server does not advertise yet (outside ``rig_topics``) is advertised when the log
    registers it.
    """

    def __init__(self, path: str | Path, server: LiveServer, **kwargs: Any) -> None:
        self.server = server
        super().__init__(path, **kwargs)

    def register_topic(self, topic: str, schema: Mapping[str, Any]) -> None:
        """Register ``topic`` in the MCAP; advertise it live unless it is advertised with that schema."""
        super().register_topic(topic, schema)
        if self.server.schema_of(topic) != schema:
            self.server.advertise(topic, schema)

    def log(self, topic: str, payload: Mapping[str, Any], log_time_ns: int | None = None) -> None:
        """Write one message to the MCAP, then publish it live with the same log time."""
        log_time_ns = time.time_ns() if log_time_ns is None else log_time_ns
        super().log(topic, payload, log_time_ns)
        self.server.publish(topic, payload, log_time_ns)
