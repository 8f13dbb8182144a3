"""The DBC codec: layouts checked by hand and against cantools, node ids, and the receive path."""

from __future__ import annotations

import math
import struct

import can
import numpy as np
import pytest
from cantools.database.errors import EncodeError
from hypothesis import given
from hypothesis import strategies as st

from hil.can.e2e import crc8_j1850, protect
from hil.can.protocol import (
    NODE_ID_MAX,
    Decoder,
    Encoder,
    FrameCounters,
    SampleCounterTracker,
    codec,
    database,
    frame_id,
    frame_records,
    is_protected,
    record_message,
)

CONTROLLER_ACCEPTS = ("SensorFrame", "SensorStrain", "Setpoint", "ModeCommand", "ParamCommand")


def test_dbc_ids_leave_room_for_every_node_id() -> None:
    ids = [m.frame_id for m in database().messages]
    assert all(i % 8 == 0 and 0x680 <= i and i + NODE_ID_MAX <= 0x6FF for i in ids)
    assert len(set(ids)) == len(ids)
    assert all(m.length == 8 and not m.is_extended_frame for m in database().messages)
    unprotected = [m.name for m in database().messages if not is_protected(m)]
    assert unprotected == ["PlantTruthAngles", "PlantTruthModal"]
    assert database().get_message_by_name("SecOcAuth").frame_id == 0x6F8  # the last id of the block


def test_sensor_frame_layout_matches_hand_packing() -> None:
    msg = Encoder(node_id=3).encode("SensorFrame", {"encoder_counts": -123456, "strain_adc_0": -300,
                                                    "strain_fault": 1}, counter=9)
    assert msg.arbitration_id == 0x693 and msg.dlc == 8 and not msg.is_extended_id
    payload = bytes([0x09 | 0x20]) + struct.pack("<ih", -123456, -300)
    assert msg.data[1:] == payload
    assert msg.data[0] == crc8_j1850(bytes([0x93, 0x06]) + payload)


def test_torque_command_layout_matches_hand_packing() -> None:
    msg = Encoder().encode("TorqueCommand", {"torque_q15": -32768, "sample_counter": 65535,
                                             "controller_state": 2, "fault_code": 3}, counter=15)
    assert msg.data[1:] == bytes([0x2F]) + struct.pack("<hH", -32768, 65535) + bytes([0x03, 0x00])


@pytest.mark.parametrize("name", [m.name for m in database().messages])
def test_every_message_round_trips_and_agrees_with_cantools(name: str) -> None:
    msg = database().get_message_by_name(name)
    values = {s.name: (s.maximum if s.is_float else int(s.maximum / s.scale)) // 2 for s in msg.signals
              if s.name not in ("crc", "counter")}
    frame = Encoder(node_id=5).encode(name, values)
    decoded = Decoder(node_id=5).decode(frame)
    assert decoded is not None and decoded.name == name
    reference = msg.decode(bytes(frame.data), decode_choices=False, scaling=False)
    assert decoded.signals == reference
    assert {k: decoded.signals[k] for k in values} == pytest.approx(values, rel=1e-6)


FAST_MESSAGES = [m.name for m in database().messages if codec(m.name).fast]


def test_fast_codec_covers_every_integer_message() -> None:
    assert "SensorFrame" in FAST_MESSAGES and "TorqueCommand" in FAST_MESSAGES
    assert [m.name for m in database().messages if m.name not in FAST_MESSAGES] == ["PlantTruthModal"]  # float32


@pytest.mark.parametrize("name", FAST_MESSAGES)
@given(data=st.data())
def test_fast_codec_agrees_with_cantools_on_random_values(name: str, data: st.DataObject) -> None:
    """Random raw values in each signal's range encode to cantools' bytes; random bytes decode to its values."""
    fast = codec(name)
    values = {f.name: data.draw(st.integers(f.low, f.high), label=f.name) for f in fast.fields}
    assert fast.encode(values, scaling=False) == fast.msg.encode(values, scaling=False)
    payload = data.draw(st.binary(min_size=8, max_size=8), label="payload")
    assert fast.decode(payload) == fast.msg.decode(payload, decode_choices=False, scaling=False)


PHYSICAL_MESSAGES = [m.name for m in database().messages if codec(m.name).physical is not None]


def _physical_value(spec, data: st.DataObject, scaling: bool):
    """A value cantools encodes: the DBC range's edges or inside it (physical with ``scaling``), raw ints without."""
    if spec.field is not None and not scaling:
        return data.draw(st.integers(spec.field.low, spec.field.high), label=spec.name)
    edges = st.sampled_from([spec.minimum, spec.maximum, 0.0, -0.0])
    inside = st.floats(spec.minimum, spec.maximum, allow_nan=False)
    return data.draw(st.one_of(edges, inside, st.integers(math.ceil(spec.minimum), math.floor(spec.maximum))),
                     label=spec.name)


def test_the_physical_encoder_covers_the_truth_frames() -> None:
    assert {"PlantTruthAngles", "PlantTruthModal", "SensorFrame"} <= set(PHYSICAL_MESSAGES)


@pytest.mark.parametrize("name", PHYSICAL_MESSAGES)
@given(data=st.data(), scaling=st.booleans())
def test_the_physical_encoder_gives_cantools_bytes_or_hands_over(name: str, data: st.DataObject, scaling: bool) -> None:
    """Physical values (``scaling``) and float32 signals: the fast encoder's bytes are cantools' bytes (its rounding,
    its float32), and what cantools refuses (beyond the range, NaN, a string) is refused alike."""
    fast = codec(name)
    values = {spec.name: _physical_value(spec, data, scaling) for spec in fast.physical}
    try:
        expected = fast.msg.encode(values, scaling=scaling)
    except EncodeError:
        with pytest.raises(EncodeError):
            fast.encode(values, scaling)
        return
    assert fast.encode(values, scaling) == expected
    spec = data.draw(st.sampled_from(fast.physical), label="spoiled")
    beyond = spec.field.high + 1 if spec.field is not None and not scaling else spec.maximum + abs(spec.maximum) + 1
    for bad in (beyond, float("nan"), float("inf")):  # same bytes (cantools takes a NaN float32) or the same error
        assert _outcome(lambda: fast.encode(values | {spec.name: bad}, scaling)) == \
               _outcome(lambda: fast.msg.encode(values | {spec.name: bad}, scaling=scaling))


def _outcome(encode):
    try:
        return encode()
    except Exception as error:  # noqa: BLE001 - the type is the outcome compared
        return type(error)


@pytest.mark.parametrize("name", FAST_MESSAGES)
def test_fast_codec_bounds_are_cantools_bounds_and_outside_values_fail_alike(name: str) -> None:
    """Each field's low/high are accepted by cantools, one beyond is refused, and the fast codec
    hands such values (and floats) to cantools: same error, same bytes."""
    fast = codec(name)
    zero = {f.name: 0 for f in fast.fields}
    for f in fast.fields:
        for inside in (f.low, f.high):
            assert fast.encode(zero | {f.name: inside}, False) == fast.msg.encode(zero | {f.name: inside}, scaling=False)
        for outside in (f.low - 1, f.high + 1):
            with pytest.raises(EncodeError):
                fast.msg.encode(zero | {f.name: outside}, scaling=False)
            with pytest.raises(EncodeError):
                fast.encode(zero | {f.name: outside}, False)
        assert fast.encode(zero | {f.name: 1.0}, False) == fast.msg.encode(zero | {f.name: 1.0}, scaling=False)


@given(st.integers(-(2**31), 2**31 - 1), st.integers(-(2**15), 2**15 - 1), st.integers(0, 7),
       st.integers(-(2**15), 2**15 - 1), st.integers(0, 65535), st.integers(0, 15), st.integers(0, 3))
def test_sensor_and_torque_frames_equal_cantools_frames_both_directions(
        encoder_counts: int, strain: int, flags: int, torque: int, sample: int, counter: int, state: int) -> None:
    """The per-sample frames from ``Encoder`` equal cantools + E2E, and ``Decoder`` returns cantools' values."""
    sensor = {"encoder_counts": encoder_counts, "strain_adc_0": strain, "encoder_fault": flags & 1,
              "strain_fault": flags >> 1 & 1, "actuator_saturated": flags >> 2}
    torque_values = {"torque_q15": torque, "sample_counter": sample, "controller_state": state,
                     "fault_code": counter, "learning_enabled": counter & 1, "torque_saturated": flags & 1,
                     "stop_request": flags >> 1 & 3}
    for name, values in (("SensorFrame", sensor), ("TorqueCommand", torque_values)):
        msg = database().get_message_by_name(name)
        frame = Encoder(node_id=4).encode(name, values, counter=counter)
        reference = protect(msg.frame_id + 4, msg.encode(values | {"crc": 0, "counter": 0}, scaling=False), counter)
        assert bytes(frame.data) == reference
        decoded = Decoder(node_id=4).decode(frame)
        assert decoded is not None
        assert decoded.signals == msg.decode(reference, decode_choices=False, scaling=False)


@pytest.mark.parametrize("name", [m.name for m in database().messages])
@given(payload=st.binary(min_size=8, max_size=8))
def test_physical_values_are_cantools_values_in_its_order(name: str, payload: bytes) -> None:
    """``DecodedFrame.physical`` (cantools' conversions of the decoder's raw values) equals cantools' scaled decode,
    key order included (the decoded topics' JSON is built from it)."""
    msg = database().get_message_by_name(name)
    fast = codec(name)
    expected = msg.decode(payload, decode_choices=False, scaling=True)
    ours = fast.physical_values(fast.decode(payload))
    assert list(ours.items()) == list(expected.items()) or _both_nan(ours, expected)


def _both_nan(ours: dict, expected: dict) -> bool:
    """Equal but for float NaNs in the same places (a NaN float32 is not equal to itself)."""
    same = lambda a, b: a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))  # noqa: E731
    return list(ours) == list(expected) and all(same(ours[k], expected[k]) for k in ours)


def test_physical_applies_dbc_scaling() -> None:
    frame = Encoder().encode("PlantTruthAngles", {"tip_angle_rad": 0.5, "hub_angle_rad": -0.25}, scaling=True)
    decoded = Decoder().decode(frame)
    assert decoded.signals["tip_angle_rad"] == 500000
    assert decoded.physical()["hub_angle_rad"] == pytest.approx(-0.25)
    torque = Decoder().decode(Encoder().encode("TorqueCommand", {"torque_q15": 16384}))
    assert torque.physical()["torque_q15"] == pytest.approx(0.5)


def test_rolling_counter_advances_per_message() -> None:
    enc = Encoder()
    counters = [enc.encode("SensorFrame", {}).data[1] & 0xF for _ in range(18)]
    assert counters == [i % 16 for i in range(18)]
    assert enc.encode("Setpoint", {}).data[1] & 0xF == 0
    assert enc.counters.sent == 19


def test_encoder_rejects_unknown_names_and_e2e_fields() -> None:
    with pytest.raises(ValueError, match="unknown flexlink message"):
        Encoder().encode("NoSuchFrame", {})
    with pytest.raises(ValueError, match="no signal"):
        Encoder().encode("SensorFrame", {"encoder": 1})
    with pytest.raises(ValueError, match="filled in"):
        Encoder().encode("SensorFrame", {"crc": 1})
    with pytest.raises(ValueError, match="node_id"):
        Encoder(node_id=8)
    assert frame_id("Setpoint", 2) == 0x6AA


def test_receive_path_classifies_and_counts() -> None:
    enc, dec = Encoder(node_id=1), Decoder(node_id=1, accept=CONTROLLER_ACCEPTS)
    good = enc.encode("SensorFrame", {"encoder_counts": 7})
    assert dec.decode(good).signals["encoder_counts"] == 7
    assert dec.decode(good) is None  # repeated
    corrupted = enc.encode("SensorFrame", {})
    corrupted.data[4] ^= 0xFF
    assert dec.decode(corrupted) is None
    short = enc.encode("SensorFrame", {})
    short.data, short.dlc = short.data[:6], 6
    assert dec.decode(short) is None
    assert dec.decode(enc.encode("PlantTruthAngles", {})) is None  # never consumed by the controller
    assert dec.decode(Encoder(node_id=2).encode("SensorFrame", {})) is None  # other node id
    assert dec.decode(can.Message(arbitration_id=0x5A1, data=bytes(8), is_extended_id=False)) is None
    assert dec.decode(can.Message(arbitration_id=0x691, data=bytes(8), is_extended_id=True)) is None
    assert dec.decode(enc.encode("SensorFrame", {})) is not None  # counter 3 after 0: two lost
    c = dec.counters
    assert (c.accepted, c.repeated, c.bad_crc, c.wrong_length, c.ignored, c.foreign) == (2, 1, 1, 1, 1, 3)
    assert c.lost == 2 and c.received == 9 and c.dropped == 7
    assert c.as_dict()["dropped"] == 7


def test_unprotected_frame_of_wrong_length_is_dropped() -> None:
    dec = Decoder()
    assert dec.decode(can.Message(arbitration_id=0x6E8, data=bytes(4), is_extended_id=False)) is None
    assert dec.counters.wrong_length == 1


@given(st.integers(0, 0x7FF), st.binary(max_size=8), st.booleans())
def test_arbitrary_frames_never_raise(arbitration_id: int, data: bytes, extended: bool) -> None:
    dec = Decoder()
    dec.decode(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended))
    c = dec.counters
    assert c.received == 1 and c.accepted + c.dropped == 1


def test_sample_counter_tracker_extends_and_wraps() -> None:
    tracker = SampleCounterTracker()
    full = [tracker.update(k % 16) for k in range(0, 70000, 3)]
    assert full == [k % 65536 for k in range(0, 70000, 3)]
    with pytest.raises(ValueError):
        tracker.update(16)


def test_frame_counters_start_at_zero() -> None:
    assert set(FrameCounters().as_dict().values()) == {0}


def _same(a, b) -> bool:
    """Equal values of one type (repr: -0.0 is not 0.0), a NaN equal to a NaN."""
    return type(a) is type(b) and (repr(a) == repr(b) or (isinstance(a, float) and math.isnan(a) and math.isnan(b)))


@pytest.mark.parametrize("name", [m.name for m in database().messages])
@given(payloads=st.lists(st.binary(min_size=8, max_size=8), min_size=1, max_size=40))
def test_array_decoder_gives_cantools_raw_and_physical_values(name: str, payloads: list[bytes]) -> None:
    """``decode_words`` and ``physical_columns`` on many payloads at once: per payload, cantools' raw and scaled
    values of the same Python type (the decoded topics' JSON is built from them)."""
    msg = database().get_message_by_name(name)
    fast = codec(name)
    assert fast.columns is not None  # every flexlink message
    raw = fast.decode_words(np.frombuffer(b"".join(payloads), "<u8"))
    physical = fast.physical_columns(raw)
    assert list(physical) == [s.name for s in msg.signals]
    for k, payload in enumerate(payloads):
        expected_raw = msg.decode(payload, decode_choices=False, scaling=False)
        expected = msg.decode(payload, decode_choices=False, scaling=True)
        assert all(_same(raw[s][k].item(), expected_raw[s]) for s in expected_raw)
        assert all(_same(physical[s][k].item(), expected[s]) for s in expected)


def _stream(seed: int, n: int, damage_frames) -> list[can.Message]:
    """Frames of every message (random values in range, their own counters), with lost, repeated, corrupted,
    short, foreign, extended and remote frames among them."""
    rng = np.random.default_rng(seed)
    encoder = Encoder(0)
    names = [m.name for m in database().messages]
    frames = []
    for k in range(n):
        name = names[int(rng.integers(len(names)))]
        fields = codec(name).fields or ()
        values = {f.name: int(rng.integers(f.low, f.high + 1)) for f in fields if f.name not in ("crc", "counter")}
        frames.append(encoder.encode(name, values, timestamp_s=1.7e9 + 1e-3 * k))
    return damage_frames(frames, rng, {"corrupted": 0.03, "short": 0.02, "lost": 0.02, "repeated": 0.02,
                                       "foreign": 0.01, "extended": 0.01, "remote": 0.01})


def _as_tuple(name, signals, physical, timestamp_s, bad):
    return name, [(k, repr(v)) for k, v in signals.items()], [(k, repr(v)) for k, v in physical.items()], \
        repr(timestamp_s), bad


@pytest.mark.parametrize("seed", range(4))
def test_block_decoder_equals_the_frame_by_frame_decoder(seed: int, damage_frames) -> None:
    """``decode_block`` over blocks of a damaged stream: the frames ``decode`` accepts, their values, times and
    out-of-range flags, and every counter, as decoding frame by frame (blocks of 1 to 300 frames)."""
    frames = _stream(seed, 3000, damage_frames)
    one, block = Decoder(0), Decoder(0)
    expected = [(k, _as_tuple(d.name, d.signals, d.physical(), d.timestamp_s, d.out_of_range))
                for k, f in enumerate(frames) if (d := one.decode(f)) is not None]
    got, start, sizes = [], 0, [1, 2, 7, 300, 64]
    while start < len(frames):
        records = frame_records(frames[start:start + sizes[len(got) % len(sizes)]])
        columns, singles = block.decode_block(records)
        for group in columns:
            physical = group.physical()
            got += [(start + int(i), _as_tuple(group.name, {s: c[k].item() for s, c in group.raw.items()},
                                               {s: c[k].item() for s, c in physical.items()},
                                               group.timestamp_s[k].item(), ()))
                    for k, i in enumerate(group.index)]
        got += [(start + i, _as_tuple(d.name, d.signals, d.physical(), d.timestamp_s, d.out_of_range))
                for i, d in singles]
        start += len(records)
    assert sorted(got) == expected
    assert block.counters == one.counters
    assert one.counters.bad_crc and one.counters.repeated and one.counters.foreign and one.counters.wrong_length


def test_frame_records_round_trip_to_the_same_frames() -> None:
    """A frame record and back (``record_message``): id, flags, DLC, data and timestamp kept; CAN FD has no record."""
    frames = [can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False, timestamp=1.5),
              can.Message(arbitration_id=0x1ABCDEF, data=bytes(range(8)), is_extended_id=True, timestamp=2.0),
              can.Message(arbitration_id=0x690, is_remote_frame=True, dlc=8, is_extended_id=False, timestamp=3.0)]
    again = [record_message(r) for r in frame_records(frames)]
    assert all(a.equals(b, timestamp_delta=0) for a, b in zip(again, frames))
    assert frame_records([can.Message(arbitration_id=1, data=bytes(12), is_fd=True)]) is None
