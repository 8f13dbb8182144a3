"""A client of the Foxglove WebSocket protocol written against the ws-protocol spec (not the SDK), for the
live-view tests and ``benchmarks/bench_live.py``: it subscribes to every channel advertised and keeps
what arrives."""

from __future__ import annotations

import json
import struct
import threading
import time

from websockets.sync.client import connect

from hil.logs.schemas import PLANT_TRUTH_TOPIC
from hil.rig.live_server import SUBPROTOCOL

MESSAGE_DATA, TIME = 0x01, 0x02
"""Binary opcodes of the protocol (server to client): message data, server time."""


class FoxgloveClient(threading.Thread):
    """Subscribes to every channel advertised; collects serverInfo, channels, messages and time stamps.

    ``read=False`` is the viewer that stops reading after the handshake: it subscribes, then never
    takes a frame off its socket again.
    """

    def __init__(self, url: str, read: bool = True) -> None:
        super().__init__(daemon=True)
        self.url, self.read = url, read
        self.server_info: dict | None = None
        self.channels: dict[int, dict] = {}
        self.messages: dict[str, list[tuple[int, dict]]] = {}
        self.times_ns: list[int] = []
        self.first_message_s: float | None = None
        self.subscribed = threading.Event()
        self.stop = threading.Event()

    def run(self) -> None:
        with connect(self.url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
            subscriptions: dict[int, str] = {}
            while not self.stop.is_set():
                try:
                    frame = ws.recv(timeout=0.1)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    self._on_json(ws, json.loads(frame), subscriptions)
                elif frame[0] == MESSAGE_DATA:
                    if self.first_message_s is None:
                        self.first_message_s = time.monotonic()
                    subscription, log_time_ns = struct.unpack_from("<IQ", frame, 1)
                    self.messages.setdefault(subscriptions[subscription], []).append(
                        (log_time_ns, json.loads(frame[13:])))
                elif frame[0] == TIME:
                    self.times_ns.append(struct.unpack_from("<Q", frame, 1)[0])
                if not self.read and self.subscribed.is_set():
                    self.stop.wait()

    def _on_json(self, ws, message: dict, subscriptions: dict[int, str]) -> None:
        if message["op"] == "serverInfo":
            self.server_info = message
        elif message["op"] == "advertise":
            new = [c for c in message["channels"] if c["id"] not in self.channels]
            for channel in new:
                self.channels[channel["id"]] = channel
                subscriptions[channel["id"] + 1000] = channel["topic"]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": c["id"] + 1000, "channelId": c["id"]} for c in new]}))
            if any(c["topic"] == PLANT_TRUTH_TOPIC for c in new):
                self.subscribed.set()
