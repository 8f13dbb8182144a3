"""The C SecOC code of the firmware bundle (firmware_model/c/flexlink_secoc.c), both AES paths (T-table and
reference): AES-128 against FIPS-197, AES-CMAC against the RFC 4493 vectors and against the ``cryptography``
package, the truncated MAC and the freshness rule bit-exact with hil/can/secoc.py and hil/can/freshness.py on
golden frames."""

from __future__ import annotations

import ctypes
import random
import shutil
import subprocess

import pytest
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from firmware_model.c_bundle import C_DIR
from hil.can.freshness import reconstruct
from hil.can.protocol import Decoder, Encoder, frame_id
from hil.can.secoc import Key, SecOcSender, authenticated_data

RFC4493_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
RFC4493_MESSAGE = bytes.fromhex("6bc1bee22e409f96e93d7e117393172aae2d8a571e03ac9c9eb76fac45af8e51"
                                "30c81c46a35ce411e5fbc1191a0a52eff69f2445df4f9b17ad2b417be66c3710")
RFC4493 = [(0, "bb1d6929e95937287fa37d129b756746"), (16, "070a16b46b4d4144f79bdd9dd04a287c"),
           (40, "dfa66747de9ae63030ca32611497c827"), (64, "51f0bebf7e3b9d92fc49741779363cfe")]


class _Key(ctypes.Structure):
    _fields_ = [("round_keys", ctypes.c_uint32 * 44), ("k1", ctypes.c_uint32 * 4), ("k2", ctypes.c_uint32 * 4)]


class _Freshness(ctypes.Structure):
    _fields_ = [("have_last", ctypes.c_uint8), ("last_fv", ctypes.c_uint64)]


@pytest.fixture(scope="module", params=["t-table", "reference"])
def lib(request, tmp_path_factory):
    """The library built with the default (T-table) AES and with -DFLEXLINK_SECOC_AES_REFERENCE (byte-oriented):
    every test runs on both."""
    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    out = tmp_path_factory.mktemp("secoc") / "libsecoc.so"
    variant = ["-DFLEXLINK_SECOC_AES_REFERENCE"] if request.param == "reference" else []
    subprocess.run(["gcc", *variant, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion",
                    "-Wno-sign-conversion", "-O2", "-fPIC", "-shared", "-o", str(out), str(C_DIR / "flexlink_secoc.c")],
                   check=True)
    library = ctypes.CDLL(str(out))
    library.flexlink_secoc_mac.restype = ctypes.c_uint32
    library.flexlink_secoc_mac.argtypes = [ctypes.POINTER(_Key), ctypes.c_uint16, ctypes.c_char_p, ctypes.c_uint32,
                                           ctypes.c_uint64]
    library.flexlink_secoc_reconstruct.restype = ctypes.c_uint64
    library.flexlink_secoc_reconstruct.argtypes = [ctypes.POINTER(_Freshness), ctypes.c_uint16]
    library.flexlink_secoc_verify.restype = ctypes.c_int
    library.flexlink_secoc_verify.argtypes = [ctypes.POINTER(_Key), ctypes.POINTER(_Freshness), ctypes.c_uint16,
                                              ctypes.c_char_p, ctypes.c_uint32, ctypes.c_uint16, ctypes.c_uint32]
    return library


def _key(lib, raw: bytes) -> _Key:
    key = _Key()
    lib.flexlink_secoc_init(ctypes.byref(key), ctypes.c_char_p(raw))
    return key


def _cmac(lib, key: _Key, message: bytes) -> bytes:
    tag = (ctypes.c_uint8 * 16)()
    lib.flexlink_aes_cmac(ctypes.byref(key), ctypes.c_char_p(message), ctypes.c_uint32(len(message)), tag)
    return bytes(tag)


def test_aes128_gives_the_fips197_example(lib) -> None:
    key = _key(lib, bytes(range(16)))
    out = (ctypes.c_uint8 * 16)()
    lib.flexlink_aes128_encrypt(ctypes.byref(key), ctypes.c_char_p(bytes.fromhex("00112233445566778899aabbccddeeff")),
                                out)
    assert bytes(out).hex() == "69c4e0d86a7b0430d8cdb78070b4c55a"


@pytest.mark.parametrize(("length", "tag"), RFC4493)
def test_cmac_gives_the_rfc4493_vectors_as_python_does(lib, length: int, tag: str) -> None:
    message = RFC4493_MESSAGE[:length]
    assert _cmac(lib, _key(lib, RFC4493_KEY), message).hex() == tag == Key(RFC4493_KEY).tag(message).hex()


def test_cmac_equals_the_cryptography_package_on_random_keys_and_lengths(lib) -> None:
    rng = random.Random(5)
    for _ in range(300):
        raw, message = rng.randbytes(16), rng.randbytes(rng.randrange(0, 70))
        reference = cmac.CMAC(algorithms.AES(raw))
        reference.update(message)
        assert _cmac(lib, _key(lib, raw), message) == reference.finalize()


def test_the_mac_of_every_secured_frame_equals_python(lib) -> None:
    """Golden frames: the SecOcAuth frames hil/can/secoc.py sends, checked by the C code (MAC and freshness)."""
    rng = random.Random(9)
    raw = rng.randbytes(16)
    c_key = _key(lib, raw)
    decoder = Decoder(3)
    for name, signals in (("ModeCommand", {"command": 1}), ("ParamCommand", {"param_id": 4, "param_value": 20_000}),
                          ("Setpoint", {"tip_setpoint_counts": -1234}), ("SensorFrame", {"encoder_counts": 99})):
        sender, encoder = SecOcSender(Key(raw), 3), Encoder(3)
        freshness = _Freshness()
        for fv in (1, 2, 5, 65535, 65536, 65537, 70_000, 1 << 40):
            frame = encoder.encode(name, signals)
            auth = decoder.decode(sender.authenticate(name, [frame], fv=fv))
            data = bytes(frame.data)
            mac = lib.flexlink_secoc_mac(ctypes.byref(c_key), frame.arbitration_id, data, 1, fv)
            assert mac == auth.signals["mac"] == Key(raw).mac(authenticated_data([frame], fv))
            lsb = auth.signals["freshness"]
            previous = freshness.last_fv if freshness.have_last else None
            assert lib.flexlink_secoc_reconstruct(ctypes.byref(freshness), lsb) == reconstruct(previous, lsb)
            expected = reconstruct(previous, lsb) == fv  # beyond 2**16 lost frames the FV cannot be rebuilt
            assert lib.flexlink_secoc_verify(ctypes.byref(c_key), ctypes.byref(freshness), frame.arbitration_id, data,
                                             1, lsb, mac) == expected
            if not expected:
                freshness.have_last, freshness.last_fv = 1, fv  # resync the test's state as an authenticated frame would
        replayed = lib.flexlink_secoc_verify(ctypes.byref(c_key), ctypes.byref(freshness), frame.arbitration_id, data,
                                             1, lsb, mac)
        assert replayed == 0  # the last frame again: its FV is not above the last one any more


def test_a_sensor_sample_of_two_frames_and_a_wrong_key_or_bit(lib) -> None:
    raw = bytes(range(16))
    encoder, sender = Encoder(0), SecOcSender(Key(raw))
    frames = [encoder.encode("SensorFrame", {"encoder_counts": 7}, counter=3),
              encoder.encode("SensorStrain", {"strain_adc_1": -5}, counter=3)]
    auth = Decoder(0).decode(sender.authenticate("SensorFrame", frames, fv=3))
    data = b"".join(bytes(f.data) for f in frames)
    assert frames[0].arbitration_id == frame_id("SensorFrame")
    for key_bytes, payload, ok in ((raw, data, 1), (bytes(16), data, 0), (raw, bytes([data[0] ^ 1]) + data[1:], 0)):
        assert lib.flexlink_secoc_verify(ctypes.byref(_key(lib, key_bytes)), ctypes.byref(_Freshness()),
                                         frames[0].arbitration_id, payload, 2, auth.signals["freshness"],
                                         auth.signals["mac"]) == ok
