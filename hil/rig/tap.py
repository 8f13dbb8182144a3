"""The bus tap of a HIL run: every frame on the bus, raw and decoded, and the plant's per-sample records
(``/plant/truth``, ``/timing``) from its step log once a second: frame by frame (raw as it arrives, decoded in
short slices between frames) or, for a HIL run's own log, a block of frames at a time (``hil.logs.block_log``)."""

from __future__ import annotations

import math
import socket
import struct
import time
from collections import deque
from pathlib import Path

import can
import numpy as np

from hil.can.protocol import FRAME_RECORD_DTYPE, Decoder, SampleUnwrapper, database, frame_record, record_message
from hil.logs.block_log import log_frame_block, log_step_block, loggable
from hil.logs.mcap_log import RunLog
from hil.logs.schemas import PLANT_TRUTH_SCHEMA, PLANT_TRUTH_TOPIC, TIMING_SCHEMA, TIMING_TOPIC
from hil.nodes.step_log import FIELDS, STEP_DTYPE, StepLogTail

TRUTH_FIELDS = ("time_s", "reference_rad", "tip_rad", "hub_rad", "torque_q15", "applied_torque_nm", "watchdog")

TAP_RECEIVE_BUFFER_BYTES = 16 << 20
BLOCK_FRAMES = 512
"""Frames a block tap logs at a time at most (a few ms of work: the host follows the bus between blocks)."""
BLOCK_S = 0.1
"""The longest a block tap keeps a frame before it logs it [s]."""
RECORD_ID = struct.Struct("<I")
"""A wire record's arbitration id (at byte 8, ``hil.can.protocol.FRAME_RECORD_DTYPE``)."""


def enlarge_receive_buffer(bus: can.BusABC) -> None:
    """Give the tap's SocketCAN socket room for lock-step bursts (no-op for the UDS bus)."""
    sock = getattr(bus, "socket", None)
    if sock is None:
        return
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, TAP_RECEIVE_BUFFER_BYTES)
            return
        except OSError:
            continue



class AnsweredStates:
    """The controller state each TorqueCommand reported, by the plant sample it answers (its unwrapped
    ``sample_counter``): ``changes`` holds ``(sample, state)`` where the state changed, in bus order."""

    def __init__(self) -> None:
        self._samples = SampleUnwrapper()
        self.changes: list[tuple[int, int]] = []

    def add(self, signals: dict[str, int]) -> None:
        """One TorqueCommand's raw signals."""
        sample, state = self._samples.update(int(signals["sample_counter"])), int(signals["controller_state"])
        if not self.changes or self.changes[-1][1] != state:
            self.changes.append((sample, state))



class TapLog:
    """The tap's frames: raw on ``/can/frames`` as they arrive, decoded onto ``/can/<Message>`` in slices.

    Checking and decoding a frame (E2E, cantools scaling, JSON of the signals) costs several
    times what logging the raw frame costs. The orchestrator calls ``decode_pending`` with a short
    time budget after each frame it receives, so decoding never holds the tap (and the host that
    follows the bus through it: the end-of-run disable is due within the controller's 50 ms sensor
    timeout) for longer than that budget, and RAM holds only the frames not decoded yet. The
    ``decoder`` sees every frame in bus order, so its counters are those of a live decode. With
    ``step_log`` (the plant process's step-log file) ``read_new_steps`` reads the samples the plant
    recorded since its last call (the orchestrator calls it once a second; the plant writes them a
    second at a time) and ``log_steps`` logs them a few at a time, so a killed run keeps all but its
    last second or two. ``states`` follows the controller state of every TorqueCommand decoded.
    """

    def __init__(self, log: RunLog, decoder: Decoder, step_log: Path | None = None, *, blocks: bool = False) -> None:
        self.log = log
        self.decoder = decoder
        self.states = AnsweredStates()
        self._pending: deque[tuple[can.Message, str]] = deque()
        self._steps = None if step_log is None else StepLogTail(step_log)
        self._step_rows = np.zeros(0, STEP_DTYPE)
        self.blocks = blocks and log.plain and type(decoder) is Decoder
        """Log a block of frames at a time (``blocks`` asked, a plain ``RunLog``, a flexlink ``Decoder``): the
        same messages; a frame waits up to ``BLOCK_S`` or ``BLOCK_FRAMES`` frames before it is logged at all."""
        self._block_since_s = 0.0
        self._records: list[bytes] = []
        self._directions: list[str] = []
        node_id = getattr(decoder, "node_id", None)  # a drive profile's decoder has none: nothing is counted
        self._own_ids = frozenset() if node_id is None else frozenset(m.frame_id + node_id for m in database().messages)
        self.own_frames = 0
        """Frames taken with an id of a flexlink message of the decoder's node id (the nodes' and hosts' frames; a
        foreign sender's too if it uses those ids); 0 for a decoder without a node id."""

    def add(self, frame: can.Message, direction: str) -> None:
        """Log ``frame`` (``rx``/``tx``) on ``/can/frames`` now and keep it for ``decode_pending`` (a block tap: keep
        it for both; a frame no record holds, CAN FD, is logged at once after the frames before it)."""
        if self.blocks:
            record = frame_record(frame)
            if record is not None:
                self.add_record(record, direction)
                return
            self._log_block()
            self.log.log_can(frame, direction)
            self._decode(frame, direction)
        else:
            self.log.log_can(frame, direction)
            self._pending.append((frame, direction))
        self.own_frames += frame.arbitration_id in self._own_ids

    def add_record(self, record: bytes, direction: str) -> None:
        """A block tap's ``add`` of one frame record (``hil.can.protocol.FRAME_RECORD_DTYPE``: the UDS wire record)."""
        if not self._records:
            self._block_since_s = time.monotonic()
        self._records.append(record)
        self._directions.append(direction)
        self.own_frames += RECORD_ID.unpack_from(record, 8)[0] in self._own_ids

    def decode_pending(self, budget_s: float | None = None) -> None:
        """Decode the frames kept so far, in order, onto ``/can/<Message>`` (log time = frame time):
        all of them, or (``budget_s``) at least one and then as many as fit in ``budget_s`` [s]. A block tap logs
        its frames when ``budget_s`` is None, ``BLOCK_FRAMES`` wait or the first has waited ``BLOCK_S``."""
        if self.blocks:
            if self._records and (budget_s is None or len(self._records) >= BLOCK_FRAMES
                                  or time.monotonic() - self._block_since_s >= BLOCK_S):
                self._log_block()
            return
        end_s = None if budget_s is None else time.monotonic() + budget_s
        while self._pending:
            frame, direction = self._pending.popleft()
            self._decode(frame, direction)
            if end_s is not None and time.monotonic() >= end_s:
                return

    def _log_block(self) -> None:
        """Log every frame record kept, raw and decoded (``hil.logs.block_log``); frame by frame when a record has no
        timestamp (``log_can`` stamps it with the time now)."""
        if not self._records:
            return
        records = np.frombuffer(b"".join(self._records), dtype=FRAME_RECORD_DTYPE)
        directions, self._records, self._directions = self._directions, [], []
        if not loggable(records):
            for record, direction in zip(records, directions):
                frame = record_message(record)
                self.log.log_can(frame, direction)
                self._decode(frame, direction)
            return
        log_frame_block(self.log, self.decoder, records, directions, self.states.add)

    def _decode(self, frame: can.Message, direction: str) -> None:
        decoded = self.decoder.decode(frame)
        if decoded is not None:
            self.log.log_decoded(decoded, direction)
            if decoded.name == "TorqueCommand":
                self.states.add(decoded.signals)

    def read_new_steps(self) -> None:
        """Read the plant's samples recorded since the last call (nothing without a step log)."""
        if self._steps is not None:
            self._step_rows = np.concatenate([self._step_rows, self._steps.read_new()])

    def log_steps(self, max_rows: int | None = None) -> None:
        """Log the samples read and not logged yet: all, or at most ``max_rows`` (the rest wait)."""
        rows = self._step_rows[:max_rows]  # [:None]: all
        self._step_rows = self._step_rows[len(rows):]
        log_plant_steps(self.log, rows)

    def decode_all(self) -> None:
        """Every frame kept and every new plant sample (the end of a run)."""
        self.decode_pending()
        self.read_new_steps()
        self.log_steps()


def log_plant_steps(log: RunLog, steps: np.ndarray) -> None:
    """``/plant/truth`` and ``/timing`` per sample, stamped with the wall time the plant sent the sample's
    frames: the clock of the CAN frames' timestamps, so one sample's topics line up in a viewer.
    The topics are registered with their first sample (no empty channel). A plain ``RunLog`` takes them as one
    block (``hil.logs.block_log.log_step_block``: the same messages)."""
    if log.plain:
        log_step_block(log, steps)
        return
    if len(steps) and PLANT_TRUTH_TOPIC not in log.topics:
        log.register_topic(PLANT_TRUTH_TOPIC, PLANT_TRUTH_SCHEMA)
        log.register_topic(TIMING_TOPIC, TIMING_SCHEMA)
    for row in steps:
        values = {name: _json_scalar(row[name]) for name in FIELDS}
        t_ns = round(values["wall_s"] * 1e9)
        log.log(PLANT_TRUTH_TOPIC, {"sample": values["sample"], **{k: values[k] for k in TRUTH_FIELDS}}, t_ns)
        log.log(TIMING_TOPIC, {"sample": values["sample"], "lateness_s": values["lateness_s"],
                               "roundtrip_s": values["roundtrip_s"], "answered": values["answered"]}, t_ns)


def _json_scalar(value: np.generic) -> int | float | bool | None:
    """A step-log field as JSON: NaN (no value) -> None."""
    item = value.item()
    return None if isinstance(item, float) and math.isnan(item) else item
