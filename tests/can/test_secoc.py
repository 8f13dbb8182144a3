"""Authenticated frames (``hil.can.secoc``): the CMAC against RFC 4493's vectors, sender and receiver, keys.

The MAC is checked against the published AES-128-CMAC test vectors (RFC 4493, section 4), the
authenticated data against its layout in ``docs/protocol.md`` built here byte by byte, and the
receiver against forged, replayed, orphaned and unanswered authenticators.
"""

import os
import stat

import can
import pytest

from hil.can.protocol import Decoder, Encoder, frame_id
from hil.can.secoc import (
    AUTH_MESSAGE,
    KEY_BYTES,
    PENDING_FRAMES,
    SECURED,
    Key,
    KeyFileError,
    SecOcReceiver,
    SecOcSender,
    authenticated_data,
    load_key,
    sensor_auth_every,
    write_key_file,
)

RFC4493_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
RFC4493_VECTORS = [  # (message, tag) of RFC 4493 section 4, examples 1-3
    (b"", "bb1d6929e95937287fa37d129b756746"),
    (bytes.fromhex("6bc1bee22e409f96e93d7e117393172a"), "070a16b46b4d4144f79bdd9dd04a287c"),
    (bytes.fromhex("6bc1bee22e409f96e93d7e117393172aae2d8a571e03ac9c9eb76fac45af8e5130c81c46a35ce411"),
     "dfa66747de9ae63030ca32611497c827"),
]


@pytest.mark.parametrize(("data", "tag"), RFC4493_VECTORS)
def test_key_tag_is_aes128_cmac(data, tag):
    key = Key(RFC4493_KEY)
    assert key.tag(data).hex() == tag
    assert key.mac(data) == int(tag[:8], 16)


def test_key_never_shows_its_bytes():
    key = Key(RFC4493_KEY)
    assert repr(key) == str(key) == "Key(***)"
    assert RFC4493_KEY.hex() not in repr(key)


@pytest.mark.parametrize("raw", [b"", bytes(15), bytes(17), "0" * 32])
def test_key_refuses_anything_but_16_bytes(raw):
    with pytest.raises(ValueError, match=f"{KEY_BYTES} bytes"):
        Key(raw)


def test_authenticated_data_layout():
    first = can.Message(arbitration_id=0x681, data=bytes(range(8)), is_extended_id=False)
    second = can.Message(arbitration_id=0x682, data=bytes(range(8, 16)), is_extended_id=False)
    fv = 0x0102030405060708
    expected = bytes([0x81, 0x06]) + bytes(range(16)) + bytes([1, 2, 3, 4, 5, 6, 7, 8])
    assert authenticated_data([first, second], fv) == expected


@pytest.mark.parametrize(("period_s", "every"), [(0.008, 1), (0.002, 1), (0.001, 2), (0.0005, 4)])
def test_sensor_auth_every_authenticates_at_least_once_per_min_period(period_s, every):
    assert sensor_auth_every(period_s) == every
    assert every * period_s >= 0.002 - 1e-12
    assert every == 1 or (every - 1) * period_s < 0.002


def _mode_frame(encoder: Encoder, command: int) -> can.Message:
    return encoder.encode("ModeCommand", {"command": command})


def _decode_auth(frame: can.Message):
    decoded = Decoder(accept=[AUTH_MESSAGE]).decode(frame)
    assert decoded is not None and decoded.name == AUTH_MESSAGE
    return decoded


@pytest.fixture
def link():
    key = Key(os.urandom(KEY_BYTES))
    return SecOcSender(key), SecOcReceiver(key), Encoder()


def test_a_genuine_frame_is_authenticated_and_moves_the_freshness(link):
    sender, receiver, encoder = link
    frame = _mode_frame(encoder, 1)
    _, auth = sender.secure("ModeCommand", frame)
    receiver.offer("ModeCommand", [frame])
    assert receiver.verify(_decode_auth(auth)) == ("ModeCommand", (frame,))
    assert receiver.last_fv["ModeCommand"] == 1
    assert receiver.stats.authenticated == 1


def test_a_forged_frame_between_a_genuine_one_and_its_authenticator_does_not_spoil_it(link):
    sender, receiver, encoder = link
    genuine, forged = _mode_frame(encoder, 1), _mode_frame(encoder, 2)
    auth = sender.authenticate("ModeCommand", [genuine])
    receiver.offer("ModeCommand", [genuine])
    receiver.offer("ModeCommand", [forged])
    assert receiver.verify(_decode_auth(auth)) == ("ModeCommand", (genuine,))
    assert receiver.stats.unauthenticated == 0


def test_a_replayed_pair_is_refused_and_counted(link):
    sender, receiver, encoder = link
    frame = _mode_frame(encoder, 1)
    _, auth = sender.secure("ModeCommand", frame)
    for _ in range(2):
        receiver.offer("ModeCommand", [frame])
        result = receiver.verify(_decode_auth(auth))
    assert result is None and receiver.rejected
    assert receiver.stats.authenticated == 1
    assert receiver.stats.unauthenticated == receiver.unauthenticated_by["ModeCommand"] == 1


def test_a_mac_under_another_key_is_refused(link):
    _, receiver, encoder = link
    intruder = SecOcSender(Key(os.urandom(KEY_BYTES)))
    frame = _mode_frame(encoder, 1)
    receiver.offer("ModeCommand", [frame])
    assert receiver.verify(_decode_auth(intruder.authenticate("ModeCommand", [frame]))) is None
    assert receiver.rejected and receiver.stats.unauthenticated == 1


def test_an_authenticator_with_nothing_waiting_is_orphaned_not_an_attack(link):
    sender, receiver, encoder = link
    auth = sender.authenticate("ModeCommand", [_mode_frame(encoder, 1)])
    assert receiver.verify(_decode_auth(auth)) is None
    assert not receiver.rejected
    assert receiver.stats.orphaned == 1 and receiver.stats.unauthenticated == 0


def test_frames_beyond_the_pending_queue_are_unanswered(link):
    _, receiver, encoder = link
    for command in range(PENDING_FRAMES + 2):
        receiver.offer("ModeCommand", [_mode_frame(encoder, command % 4)])
    assert receiver.stats.unanswered == 2
    receiver.forget("ModeCommand")
    assert receiver.stats.unanswered == 2 + PENDING_FRAMES
    assert receiver.last_fv["ModeCommand"] is None


def test_without_a_key_only_the_freshness_is_checked(link):
    sender, _, encoder = link
    offline = SecOcReceiver(None)
    frame = _mode_frame(encoder, 1)
    _, auth = sender.secure("ModeCommand", frame)
    offline.offer("ModeCommand", [frame])
    assert offline.verify(_decode_auth(auth)) is not None


def test_the_sender_refuses_a_message_that_is_not_secured(link):
    sender, _, encoder = link
    with pytest.raises(ValueError, match="not a secured message"):
        sender.authenticate("TelemetryCost", [_mode_frame(encoder, 1)])
    assert "ModeCommand" in SECURED and frame_id(AUTH_MESSAGE) > 0


def test_key_file_round_trip_mode_0600_and_never_overwritten(tmp_path):
    path = write_key_file(tmp_path / "k.key", RFC4493_KEY)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert load_key(path).tag(b"") == Key(RFC4493_KEY).tag(b"")
    with pytest.raises(FileExistsError):
        write_key_file(path)


def test_load_key_refuses_a_readable_or_malformed_file(tmp_path):
    path = write_key_file(tmp_path / "k.key")
    path.chmod(0o644)
    with pytest.raises(KeyFileError, match="mode 0644"):
        load_key(path)
    bad = tmp_path / "bad.key"
    bad.write_text("nothex\n")
    bad.chmod(0o600)
    with pytest.raises(KeyFileError, match="32 hex digits"):
        load_key(bad)
    with pytest.raises(KeyFileError, match="No such file"):
        load_key(tmp_path / "missing.key")


def test_a_trip_follower_moves_its_sender_to_an_authenticated_sync_and_refuses_an_older_or_forged_one():
    """Protocol version 5: the host builds its FVs in the controller's trip, announced by the trip sync."""
    from hil.can.secoc import SYNC_MESSAGE, TripFollower

    key = Key(RFC4493_KEY)
    host = SecOcSender(key)
    seen = []
    follower = TripFollower(key, host, on_trip=seen.append)
    controller = Encoder(0)

    def sync(trip, sync_key=key):
        heartbeat = controller.encode("HeartbeatController", {"node_state": 0, "protocol_version": 5})
        return [heartbeat, SecOcSender(sync_key, trip=trip).authenticate(SYNC_MESSAGE, [heartbeat])]

    assert [follower.on_frame(f) for f in sync(3)] == [False, True] and host.trip == 3 and seen == [3]
    for frames in (sync(2), sync(9, Key(bytes(16)))):  # an older trip's (replayed), a forged one
        assert not any(follower.on_frame(f) for f in frames)
    assert host.trip == 3 and follower.refused == 2
    assert Decoder(0).decode(host.authenticate("ModeCommand", [_mode_frame(controller, 1)])).signals["freshness"] == 1
