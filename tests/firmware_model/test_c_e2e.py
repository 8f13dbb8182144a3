"""The C E2E code of the firmware bundle (firmware_model/c/flexlink_e2e.c) against the Python
E2E code (hil/can/e2e.py) on shared golden frames: every protected DBC message of every node id,
and one receive sequence with repeats, gaps, reordering and corruption."""

from __future__ import annotations

import ctypes
import random
import shutil
import subprocess

import pytest

from firmware_model.c_bundle import C_DIR
from hil.can.e2e import E2EChecker, E2EStatus, crc8_j1850
from hil.can.protocol import NODE_ID_MAX, Encoder, database, is_protected

STATUS = {0: E2EStatus.OK, 1: E2EStatus.WRONG_LENGTH, 2: E2EStatus.BAD_CRC, 3: E2EStatus.REPEATED,
          4: E2EStatus.OUT_OF_ORDER, 5: E2EStatus.CONFLICTING}


class _Checker(ctypes.Structure):
    _fields_ = [("data_id", ctypes.c_uint16), ("max_delta", ctypes.c_uint8), ("sequence", ctypes.c_uint8),
                ("have_last", ctypes.c_uint8), ("last_counter", ctypes.c_uint8), ("candidate_counter", ctypes.c_uint8),
                ("candidate_run", ctypes.c_uint8), ("last_data", ctypes.c_uint8 * 8), ("lost", ctypes.c_uint32)]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    out = tmp_path_factory.mktemp("e2e") / "libe2e.so"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-O2", "-fPIC",
                    "-shared", "-o", str(out), str(C_DIR / "flexlink_e2e.c")], check=True)
    library = ctypes.CDLL(str(out))
    library.flexlink_e2e_crc8.restype = ctypes.c_uint8
    library.flexlink_e2e_frame_crc.restype = ctypes.c_uint8
    library.flexlink_e2e_check.restype = ctypes.c_int
    return library


def _buffer(data: bytes):
    return (ctypes.c_uint8 * len(data)).from_buffer_copy(data)


def test_crc8_check_value_and_random_data_equal_python(lib) -> None:
    assert lib.flexlink_e2e_crc8(_buffer(b"123456789"), 9) == 0x4B == crc8_j1850(b"123456789")
    rng = random.Random(7)
    for _ in range(500):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20)))
        assert lib.flexlink_e2e_crc8(_buffer(data), len(data)) == crc8_j1850(data)


def _golden_frames():
    rng = random.Random(11)
    for msg in database().messages:
        if not is_protected(msg):
            continue
        for node_id in range(NODE_ID_MAX + 1):
            encoder = Encoder(node_id)
            for counter in (0, 5, 15):
                values = {}
                for s in msg.signals:
                    if s.name in ("crc", "counter"):
                        continue
                    low, high = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)
                    low, high = max(low, round(s.minimum / s.scale)), min(high, round(s.maximum / s.scale))
                    values[s.name] = rng.randint(low, high)
                yield encoder.encode(msg.name, values, counter=counter), counter


def test_every_protected_message_of_every_node_id_gets_the_python_crc(lib) -> None:
    count = 0
    for frame, counter in _golden_frames():
        data = bytes(frame.data)
        assert lib.flexlink_e2e_frame_crc(ctypes.c_uint16(frame.arbitration_id), _buffer(data)) == data[0]
        unprotected = bytearray(data)
        unprotected[0] = 0
        unprotected[1] &= 0xF0
        buffer = _buffer(bytes(unprotected))
        lib.flexlink_e2e_protect(ctypes.c_uint16(frame.arbitration_id), buffer, ctypes.c_uint8(counter))
        assert bytes(buffer) == data
        count += 1
    assert count == 14 * (NODE_ID_MAX + 1) * 3  # every protected message, node id and counter


def test_the_receive_sequence_is_classified_as_in_python(lib) -> None:
    data_id = 0x690 + 3
    encoder = Encoder(3)
    counters = [0, 1, 1, 2, 5, 4, 9, 10, 11, 15, 0, 0, 3, 4, 12, 5, 13, 14]
    frames = [bytes(encoder.encode("SensorFrame", {"encoder_counts": i}, counter=c).data) for i, c in enumerate(counters)]
    frames.insert(4, bytes([frames[3][0] ^ 0x01]) + frames[3][1:])  # bad CRC
    frames.insert(7, frames[6][:6])                                  # wrong length
    frames.insert(2, frames[1])                                      # the same frame again: repeated
    python = E2EChecker(data_id)
    checker = _Checker(data_id=data_id, max_delta=3, sequence=1)
    c_statuses = [STATUS[lib.flexlink_e2e_check(ctypes.byref(checker), _buffer(f), len(f))] for f in frames]
    py_statuses = [python.check(f) for f in frames]
    assert c_statuses == py_statuses
    assert checker.lost == python.lost
    assert {E2EStatus.OK, E2EStatus.REPEATED, E2EStatus.CONFLICTING, E2EStatus.OUT_OF_ORDER, E2EStatus.BAD_CRC,
            E2EStatus.WRONG_LENGTH} <= set(py_statuses)
