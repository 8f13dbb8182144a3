"""The C trip counter (firmware_model/c/flexlink_nvm.c) on a RAM page behind its driver's function pointers, page
images bit-exact with hil/can/freshness_store.py, and the C freshness of protocol version 5
(flexlink_secoc.c: FVs in a trip, the trip sync's MAC) against hil/can/freshness.py and hil/can/secoc.py."""

from __future__ import annotations

import ctypes
import shutil
import subprocess

import pytest

from firmware_model.c_bundle import C_DIR
from hil.can.freshness import reconstruct_in_trip, trip_fv
from hil.can.freshness_store import ENTRIES, PAGE_BYTES, NvmCounter, NvmPage, entry_bytes
from hil.can.protocol import Decoder, Encoder
from hil.can.secoc import SYNC_MESSAGE, Key, SecOcSender, authenticated_data

OK, BLANK, EXHAUSTED = 0, 1, 2
KEY_BYTES = bytes(range(16))

_ERASE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p)
_PROGRAM = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint32, ctypes.c_uint32)


class _Driver(ctypes.Structure):
    _fields_ = [("erase", _ERASE), ("program", _PROGRAM), ("page", ctypes.POINTER(ctypes.c_uint8)),
                ("ctx", ctypes.c_void_p)]


class _Counter(ctypes.Structure):
    _fields_ = [("driver", ctypes.POINTER(_Driver)), ("value", ctypes.c_uint32), ("next_entry", ctypes.c_uint32)]


class _Key(ctypes.Structure):
    _fields_ = [("round_keys", ctypes.c_uint32 * 44), ("k1", ctypes.c_uint32 * 4), ("k2", ctypes.c_uint32 * 4)]


class _Freshness(ctypes.Structure):
    _fields_ = [("have_last", ctypes.c_uint8), ("last_fv", ctypes.c_uint64)]


class RamPage:
    """A flash page in RAM with the flash rules (erase to 0xFF; program only an erased double-word), counted."""

    def __init__(self, image: bytes = b"\xff" * PAGE_BYTES) -> None:
        self.data = (ctypes.c_uint8 * PAGE_BYTES).from_buffer_copy(image)
        self.erases = self.programs = 0
        self._erase, self._program = _ERASE(self.erase), _PROGRAM(self.program)
        self.driver = _Driver(self._erase, self._program, ctypes.cast(self.data, ctypes.POINTER(ctypes.c_uint8)), None)

    def erase(self, ctx) -> int:
        ctypes.memset(self.data, 0xFF, PAGE_BYTES)
        self.erases += 1
        return 0

    def program(self, ctx, offset, lo, hi) -> int:
        if offset % 8 or bytes(self.data[offset:offset + 8]) != b"\xff" * 8:
            return 1
        self.data[offset:offset + 8] = list(lo.to_bytes(4, "little") + hi.to_bytes(4, "little"))
        self.programs += 1
        return 0

    def image(self) -> bytes:
        return bytes(self.data)


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    out = tmp_path_factory.mktemp("nvm") / "libnvm.so"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion",
                    "-Wno-sign-conversion", "-O2", "-fPIC", "-shared", "-o", str(out), str(C_DIR / "flexlink_nvm.c"),
                    str(C_DIR / "flexlink_secoc.c")], check=True)
    library = ctypes.CDLL(str(out))
    for name in ("flexlink_nvm_open",):
        getattr(library, name).argtypes = [ctypes.POINTER(_Counter), ctypes.POINTER(_Driver)]
    library.flexlink_nvm_advance.argtypes = [ctypes.POINTER(_Counter)]
    library.flexlink_nvm_raise_to.argtypes = [ctypes.POINTER(_Counter), ctypes.c_uint32]
    library.flexlink_nvm_commission.argtypes = [ctypes.POINTER(_Driver), ctypes.c_uint32]
    library.flexlink_secoc_trip_fv.restype = ctypes.c_uint64
    library.flexlink_secoc_trip_fv.argtypes = [ctypes.c_uint32, ctypes.c_uint32]
    library.flexlink_secoc_reconstruct.restype = ctypes.c_uint64
    library.flexlink_secoc_reconstruct.argtypes = [ctypes.POINTER(_Freshness), ctypes.c_uint16]
    library.flexlink_secoc_freshness_start.argtypes = [ctypes.POINTER(_Freshness), ctypes.c_uint32]
    library.flexlink_secoc_verify_in_trip.argtypes = [ctypes.POINTER(_Key), ctypes.POINTER(_Freshness), ctypes.c_uint32,
                                                      ctypes.c_uint16, ctypes.c_char_p, ctypes.c_uint32, ctypes.c_uint16,
                                                      ctypes.c_uint32]
    library.flexlink_secoc_sync_mac.restype = ctypes.c_uint32
    library.flexlink_secoc_sync_mac.argtypes = [ctypes.POINTER(_Key), ctypes.c_uint16, ctypes.c_char_p, ctypes.c_uint32]
    return library


def _open(lib, page):
    counter = _Counter()
    return lib.flexlink_nvm_open(ctypes.byref(counter), ctypes.byref(page.driver)), counter


def test_c_and_python_write_the_same_page_over_1000_resets_with_the_same_erases(lib, tmp_path):
    ram = RamPage()
    assert lib.flexlink_nvm_commission(ctypes.byref(ram.driver), 0) == OK
    path = tmp_path / "nvm.bin"
    python = NvmCounter.open(path)
    erases = 0
    for trip in range(1, 1001):
        status, counter = _open(lib, ram)  # a power cycle of the C node: the page re-read
        assert status == OK and lib.flexlink_nvm_advance(ctypes.byref(counter)) == OK and counter.value == trip
        python = NvmCounter(NvmPage(path))
        python.advance()
        erases += python.page.erases
        assert ram.image() == path.read_bytes()
    assert ram.erases - 1 == erases == 1000 // ENTRIES  # the C count includes its commissioning erase


def test_c_reads_a_page_python_wrote_and_skips_a_torn_entry(lib, tmp_path):
    path = tmp_path / "nvm.bin"
    counter = NvmCounter.open(path)
    for _ in range(5):
        counter.advance()
    counter.page.program(6 * 8, entry_bytes(6)[:4] + b"\x00" * 4)  # torn: 6 never used
    ram = RamPage(path.read_bytes())
    status, c_counter = _open(lib, ram)
    assert status == OK and (c_counter.value, c_counter.next_entry) == (5, 7)
    assert lib.flexlink_nvm_advance(ctypes.byref(c_counter)) == OK and c_counter.value == 6
    assert NvmCounter(NvmPage(_write(tmp_path / "back.bin", ram.image()))).value == 6


def _write(path, image):
    path.write_bytes(image)
    return path


def test_a_blank_page_is_refused_the_maximum_stops_and_raise_to_only_goes_up(lib):
    status, _ = _open(lib, RamPage())
    assert status == BLANK
    ram = RamPage()
    lib.flexlink_nvm_commission(ctypes.byref(ram.driver), 0xFFFF)
    status, counter = _open(lib, ram)
    assert status == OK and lib.flexlink_nvm_advance(ctypes.byref(counter)) == EXHAUSTED and counter.value == 0xFFFF
    ram = RamPage()
    lib.flexlink_nvm_commission(ctypes.byref(ram.driver), 3)
    _, counter = _open(lib, ram)
    assert lib.flexlink_nvm_raise_to(ctypes.byref(counter), 2) == OK and counter.value == 3 and ram.programs == 1
    assert lib.flexlink_nvm_raise_to(ctypes.byref(counter), 9) == OK and counter.value == 9 and ram.programs == 2


def _c_key(lib):
    key = _Key()
    lib.flexlink_secoc_init(ctypes.byref(key), ctypes.c_char_p(KEY_BYTES))
    return key


def test_c_freshness_in_a_trip_equals_python_and_a_recording_of_another_trip_is_refused(lib):
    assert lib.flexlink_secoc_trip_fv(7, 123) == trip_fv(7, 123)
    for trip in (0, 1, 2, 0xFFFF):
        for lsb in (0, 1, 0x1234, 0xFFFF):
            freshness = _Freshness()
            lib.flexlink_secoc_freshness_start(ctypes.byref(freshness), trip)
            assert lib.flexlink_secoc_reconstruct(ctypes.byref(freshness), lsb) == reconstruct_in_trip(None, lsb, trip)
    key, sender, encoder, decoder = _c_key(lib), SecOcSender(Key(KEY_BYTES), trip=1), Encoder(0), Decoder(0)
    frames = [encoder.encode("ModeCommand", {"command": 1}) for _ in range(3)]
    recorded = [decoder.decode(sender.authenticate("ModeCommand", [f])) for f in frames]
    sender.set_trip(2)
    fresh = decoder.decode(sender.authenticate("ModeCommand", [frames[0]]))

    def verify(freshness, trip, frame, auth):
        return lib.flexlink_secoc_verify_in_trip(ctypes.byref(key), ctypes.byref(freshness), trip, frame.arbitration_id,
                                                 bytes(frame.data), 1, auth.signals["freshness"], auth.signals["mac"])

    in_trip_2 = _Freshness()
    lib.flexlink_secoc_freshness_start(ctypes.byref(in_trip_2), 2)
    assert not any(verify(in_trip_2, 2, f, a) for f, a in zip(frames, recorded, strict=True))  # the old trip's
    assert verify(in_trip_2, 2, frames[0], fresh) and in_trip_2.last_fv == trip_fv(2, 1)
    in_trip_1 = _Freshness()
    lib.flexlink_secoc_freshness_start(ctypes.byref(in_trip_1), 1)
    assert all(verify(in_trip_1, 1, f, a) for f, a in zip(frames, recorded, strict=True))  # in its own trip: taken


def test_the_c_trip_sync_mac_equals_python(lib):
    key, sender = _c_key(lib), SecOcSender(Key(KEY_BYTES), trip=513)
    heartbeat = Encoder(0).encode("HeartbeatController", {"node_state": 0, "protocol_version": 5, "uptime_ms": 100})
    auth = Decoder(0).decode(sender.authenticate(SYNC_MESSAGE, [heartbeat]))
    assert auth.signals["freshness"] == 513
    mac = lib.flexlink_secoc_sync_mac(ctypes.byref(key), heartbeat.arbitration_id, bytes(heartbeat.data), 513)
    assert mac == auth.signals["mac"] == Key(KEY_BYTES).mac(authenticated_data([heartbeat], trip_fv(513, 0)))
