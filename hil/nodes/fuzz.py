"""Random frames for both node cores: every flexlink id, DLC 0..8, valid and invalid E2E and MAC, replayed
and reordered — and the accounting the cores must keep (``docs/security.md``, ``benchmarks/bench_fuzz.py``).

``random_frames(rng, key)`` yields frames of five kinds in random order: random bytes on a random id
(any DLC), a DBC message with random in-range signals and a valid CRC, the same with one byte flipped,
a SecOcAuth made with the deployment key or another one, and a replay of an earlier frame.
``check_accounting(counters)`` is the invariant: every received frame is in exactly one decoder
counter (accepted, foreign, ignored or one rejection). ``plant_takes`` hands one frame to the plant core and
says whether the plant took a non-zero torque from a frame that does not say RUN (must never happen).
"""

from __future__ import annotations

import random
from collections.abc import Iterator, Mapping

import can

from hil.can.protocol import Encoder, database
from hil.can.secoc import SECURED, Key, SecOcSender
from hil.nodes.plant_node import PlantNode

REJECTIONS = ("foreign", "ignored", "wrong_length", "bad_crc", "repeated", "conflicting", "out_of_order", "stale",
              "undecodable")
KINDS = ("noise", "valid", "flipped", "auth", "replay")


def _signals(rng: random.Random, msg) -> dict[str, int]:
    values = {}
    for s in msg.signals:
        if s.name in ("crc", "counter") or s.is_float:
            continue
        low = -(1 << (s.length - 1)) if s.is_signed else 0
        high = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        if s.minimum is not None and s.scale > 0:
            low, high = max(low, round(s.minimum / s.scale)), min(high, round(s.maximum / s.scale))
        values[s.name] = rng.randint(low, high)
    return values


def random_frames(rng: random.Random, key: Key, count: int, node_id: int = 0) -> Iterator[can.Message]:
    """``count`` random frames of the kinds in the module docstring (counters chosen at random too)."""
    messages = [m for m in database().messages if m.name != "PlantTruthModal"]
    encoder, senders = Encoder(node_id), (SecOcSender(key, node_id), SecOcSender(Key(bytes(16)), node_id))
    sent: list[can.Message] = []
    for _ in range(count):
        kind = rng.choice(KINDS)
        if kind == "noise" or (kind == "replay" and not sent):
            frame = can.Message(arbitration_id=0x680 + rng.randrange(0x80), is_extended_id=False,
                                data=rng.randbytes(rng.randint(0, 8)))
        elif kind == "replay":
            frame = rng.choice(sent[-64:])
        elif kind == "auth":
            name = rng.choice(list(SECURED))
            fv = rng.randrange(1 << 20)
            secured = encoder.encode(name, _signals(rng, database().get_message_by_name(name)))
            frame = rng.choice(senders).authenticate(name, [secured], fv=fv)
        else:
            msg = rng.choice(messages)
            counter = rng.randrange(16) if "counter" in {s.name for s in msg.signals} else None
            frame = encoder.encode(msg.name, _signals(rng, msg), counter=counter)
            if kind == "flipped":
                data = bytearray(frame.data)
                data[rng.randrange(8)] ^= 1 << rng.randrange(8)
                frame = can.Message(arbitration_id=frame.arbitration_id, data=bytes(data), is_extended_id=False)
        sent.append(frame)
        yield frame


def check_accounting(counters: Mapping[str, int]) -> None:
    """``AssertionError`` unless ``received`` = accepted + every rejection counter."""
    total = counters["accepted"] + sum(counters[k] for k in REJECTIONS)
    if counters["received"] != total:
        raise AssertionError(f"received {counters['received']} != accepted + rejections {total}: {dict(counters)}")


def plant_takes(plant: PlantNode, frame: can.Message, now_s: float) -> tuple[list[can.Message], bool]:
    """Hand ``frame`` to ``plant`` (``PlantNode.on_frame`` at ``now_s`` [s]); its frames, and True when the plant took a
    non-zero torque from it while it does not say RUN.

    Taken: the frame is counted in ``torque_outside_run`` *and* it set the sample's answer (a new answer, not the one
    already taken) to a non-zero torque. The answer the plant already holds for the sample (the genuine RUN one) is
    not the frame's: a non-RUN frame after it is refused, leaves it in place and starts a stop, whose torque replaces
    it at ``end_sample``.
    """
    outside, answer = plant.torque_outside_run, plant._answer
    out = plant.on_frame(frame, now_s)
    taken = plant._answer is not answer and plant._answer is not None and plant._answer[0] != 0
    return out, taken and plant.torque_outside_run != outside
