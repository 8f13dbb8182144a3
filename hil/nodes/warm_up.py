"""The rehearsal before a real-time run: the sample path run on a throwaway pair of node cores, in process.

The first samples of a node pay for first calls: CPython specializes a function's bytecode only after its first
executions, the codecs' per-message tables and the SecOC CMAC contexts are built on first use, numpy's paths are
looked up the first time. Measured on the 2-core host at 1 ms: the first sample costs the plant's ``begin_sample``
~0.5 ms, the controller's answer ~0.6 ms (2.5 ms when a full collection lands in it), the telemetry poll ~0.3 ms,
two to three times later samples — at 1 kHz the first two to four samples went unanswered. ``rehearse`` runs
``REHEARSAL_SAMPLES`` samples through a ``PlantNode`` and a ``ControllerNode`` of their own (fresh pieces from
``hil.core.settings.prepare``, a throwaway key, a step log in RAM) before the node's bus opens: the code and the
module-level caches the real node uses are warm, and nothing of the rehearsal (counters, freshness values, the
controller's weights, the plant's state) is the real node's. The node CLIs call it in real-time runs only (a
lock-step run has no deadline and starts faster without it).
"""

from __future__ import annotations

import time

import can

from hil.can.contract import ModeCode
from hil.can.protocol import Encoder
from hil.can.secoc import Key, SecOcSender, generate_key
from hil.core.settings import SimParts
from hil.nodes.controller_node import ControllerNode
from hil.nodes.plant_node import PlantNode

REHEARSAL_SAMPLES = 64
"""Samples of the rehearsal: every decimated frame (telemetry, modal truth: one in 8 at 1 ms) and every
authenticated one (one in 2 and one in 4) goes by several times."""


def rehearse(parts: SimParts, node_id: int = 0, samples: int = REHEARSAL_SAMPLES) -> int:
    """Run ``samples`` closed-loop samples (enable, sensor frames, answers, authenticators, telemetry, truth) through
    a plant and a controller core built on ``parts``; the number of samples answered (``samples`` when the path ran
    end to end)."""
    key = Key(generate_key())
    plant = PlantNode(parts.plant, parts.reference, node_id, key=key)
    controller = ControllerNode(parts.controller, node_id, key=key)
    now_s = time.time()
    host = SecOcSender(key, node_id)
    enable = Encoder(node_id).encode("ModeCommand", {"command": int(ModeCode.ENABLE)}, timestamp_s=now_s)
    _deliver(controller, host.secure("ModeCommand", enable, timestamp_s=now_s), now_s)
    answered = 0
    for _ in range(samples):
        now_s = time.time()
        for frame in _deliver(controller, plant.begin_sample(now_s, 0.0), now_s):
            plant.on_frame(frame, now_s)
        answered += plant.answered
        plant.end_sample()
        controller.poll(now_s)
    return answered


def _deliver(controller: ControllerNode, frames: list[can.Message], now_s: float) -> list[can.Message]:
    """Each frame to the controller as its I/O loop hands it over (``answer`` then ``follow_up``); what it sends."""
    return [out for frame in frames for out in controller.answer(frame, now_s) + controller.follow_up(now_s)]
