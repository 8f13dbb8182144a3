"""Authenticated frames, AUTOSAR SecOC style: truncated AES-128-CMAC over id + payload + freshness.

A secured message (ModeCommand, ParamCommand, Setpoint, and the SensorFrame of an authenticated
sample with its SensorStrain) is followed by one SecOcAuth frame (``flexlink.dbc``,
``docs/protocol.md`` "Authentication", ``docs/security.md``)::

    data to authenticate = arbitration id of the secured frame (2 bytes, LE)
                           || its 8 data bytes (|| SensorStrain's 8 bytes when it was sent)
                           || freshness value (8 bytes, big-endian)
    mac = AES-128-CMAC(key, data to authenticate)[:4]  (SecOcAuth ``mac``: the 4 bytes big-endian)

Protocol version 5 adds two secured messages the controller sends: TorqueCommand (one in
``torque_auth_every(period)``, the plant stops on a missing or bad one) and HeartbeatController, the *trip
sync*: its SecOcAuth carries the controller's whole trip counter in ``freshness`` and the FV is
``trip << 32`` (``hil.can.freshness_store``). Every FV lies in the trip of the controller
(``trip << 32 | count``): ``SecOcSender.set_trip`` and ``SecOcReceiver.set_trip`` move a stream to a new
trip, and a receiver never authenticates an FV of another trip (trip 0: a controller without a trip
counter, FVs as in version 3).

``SecOcSender`` builds the SecOcAuth frames; ``SecOcReceiver`` keeps the last few secured frames
of each message that have not been authenticated yet (``PENDING_FRAMES``), checks each SecOcAuth
against them, newest first, and hands on the one it authenticates: a forged frame slipped in
between a genuine frame and its authenticator does not make the genuine one fail. Only an
authenticated frame moves a stream's freshness value (``hil.can.freshness``). Everything else is
counted: ``unauthenticated`` (an authenticator that matches none of the frames waiting: forged,
replayed, a key mismatch — an attack), ``orphaned`` (an authenticator with nothing waiting: its
secured frame was dropped on receipt, e.g. stale, or a lone forged one) and ``unanswered`` (a
secured frame no authenticator ever came for).

The key: 16 random bytes per deployment (``generate_key``), kept in a file of 32 hex digits
readable by its owner only (``write_key_file``; ``load_key`` refuses a file any other user can
read or write, or one owned by someone else). ``Key`` never shows its bytes (repr, str).
"""

from __future__ import annotations

import math
import os
import secrets
import stat
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import can
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from hil.can.freshness import (
    FreshnessCounter,
    check_fv,
    reconstruct_in_trip,
    trip_fv,
    trip_of,
    truncate,
)
from hil.can.protocol import DecodedFrame, Decoder, Encoder, message

KEY_BYTES = 16
MAC_BYTES = 4
AUTH_MESSAGE = "SecOcAuth"
PENDING_FRAMES = 4
"""Secured frames of one message kept waiting for their authenticator (the rest are ``unanswered``)."""
SENSOR_AUTH_MIN_PERIOD_S = 0.002
"""The plant authenticates one sample per this much time at least: every sample at 8 ms, every 2nd at 1 ms."""
TORQUE_AUTH_MIN_PERIOD_S = 0.004
"""The controller authenticates one TorqueCommand per this much time at least: every one at 8 ms (and down to
4 ms), every 4th at 1 ms (the bus-load limit, ``docs/security.md``)."""
SYNC_MESSAGE = "HeartbeatController"
"""The secured message that carries the controller's trip counter (the trip sync)."""
KEY_FILE_MODE = 0o600
KEY_FILE_ENV = "FLEXLINK_KEY_FILE"
"""Environment variable naming the key file when ``--key-file`` is not given."""

SECURED: dict[str, int] = {
    str(name): int(value) for value, name in message(AUTH_MESSAGE).get_signal_by_name("secured_message").choices.items()
}
"""Secured message name -> SecOcAuth ``secured_message`` code (the DBC's value table)."""
SECURED_NAMES: dict[int, str] = {code: name for name, code in SECURED.items()}


class KeyFileError(ValueError):
    """A key file that cannot be used: missing, too open, someone else's, malformed (message names why)."""


class Key:
    """An AES-128 key for SecOC MACs. The bytes are never shown (``repr`` and ``str`` say ``Key(***)``)."""

    __slots__ = ("_cmac",)

    def __init__(self, raw: bytes) -> None:
        if not isinstance(raw, bytes) or len(raw) != KEY_BYTES:
            raise ValueError(f"a SecOC key is {KEY_BYTES} bytes; got {len(raw) if isinstance(raw, bytes) else raw!r}")
        self._cmac = cmac.CMAC(algorithms.AES(raw))

    def tag(self, data: bytes) -> bytes:
        """The full 16-byte AES-128-CMAC of ``data``."""
        mac = self._cmac.copy()
        mac.update(data)
        return mac.finalize()

    def mac(self, data: bytes) -> int:
        """The truncated MAC: the first ``MAC_BYTES`` bytes of the tag as a big-endian integer."""
        return int.from_bytes(self.tag(data)[:MAC_BYTES], "big")

    def __repr__(self) -> str:
        return "Key(***)"

    __str__ = __repr__


def sensor_auth_every(period_s: float) -> int:
    """Samples per authenticated sample: the smallest n with ``n * period_s >= SENSOR_AUTH_MIN_PERIOD_S``.

    The sample whose number k has ``k % n == 0`` carries a SecOcAuth (every sample at 8 ms).
    """
    return max(1, math.ceil(SENSOR_AUTH_MIN_PERIOD_S / period_s - 1e-9))


def torque_auth_every(period_s: float) -> int:
    """Samples per authenticated TorqueCommand: the smallest n with ``n * period_s >= TORQUE_AUTH_MIN_PERIOD_S``.

    The answer to sample k (``sample_counter``) with ``k % n == 0`` is followed by its SecOcAuth.
    """
    return max(1, math.ceil(TORQUE_AUTH_MIN_PERIOD_S / period_s - 1e-9))


def generate_key() -> bytes:
    """16 bytes from the operating system's CSPRNG."""
    return secrets.token_bytes(KEY_BYTES)


def write_key_file(path: str | Path, raw: bytes | None = None) -> Path:
    """Create ``path`` (mode 0600, refused if it exists) holding ``raw`` (default: a new key) as 32 hex digits."""
    path = Path(path)
    raw = generate_key() if raw is None else raw
    Key(raw)  # length check
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, KEY_FILE_MODE)
    try:
        os.fchmod(fd, KEY_FILE_MODE)  # whatever the umask
        os.write(fd, (raw.hex() + "\n").encode())
    finally:
        os.close(fd)
    return path


def load_key(path: str | Path) -> Key:
    """The key in ``path``; ``KeyFileError`` naming what is wrong (permissions looser than 0600, owner, format)."""
    return Key(load_raw_key(path))


def load_raw_key(path: str | Path) -> bytes:
    """The 16 key bytes in ``path``, checked as ``load_key`` checks them: for provisioning a device's key
    page (``flexlink controller --controller pil`` writes them into the image's flash)."""
    path = Path(path)
    try:
        info = path.stat()
    except OSError as err:
        raise KeyFileError(f"key file {str(path)!r}: {err.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise KeyFileError(f"key file {str(path)!r} is not a regular file")
    mode = stat.S_IMODE(info.st_mode)
    if mode & 0o077:
        raise KeyFileError(f"key file {str(path)!r} has mode {mode:04o}; allowed: readable by its owner only "
                        f"(chmod 600 {path})")
    if info.st_uid != os.getuid():
        raise KeyFileError(f"key file {str(path)!r} belongs to uid {info.st_uid}, not to this user ({os.getuid()})")
    text = path.read_text().strip()
    try:
        raw = bytes.fromhex(text)
    except ValueError:
        raw = b""
    if len(raw) != KEY_BYTES:
        raise KeyFileError(f"key file {str(path)!r} must hold {2 * KEY_BYTES} hex digits (flexlink keygen makes one)")
    return raw


def authenticated_data(frames: Sequence[can.Message | DecodedFrame], fv: int) -> bytes:
    """The data to authenticate: first frame's id (2 bytes LE), every frame's 8 bytes, FV (8 bytes BE) (a frame:
    a ``can.Message`` or the ``DecodedFrame`` a receiver made of it, which carries the same id and bytes)."""
    head = frames[0].arbitration_id.to_bytes(2, "little")
    return head + b"".join(bytes(f.data) for f in frames) + check_fv(fv).to_bytes(8, "big")


class SecOcSender:
    """The SecOcAuth frames of one sender: one FV counter per secured message (or an explicit FV), in ``trip``."""

    def __init__(self, key: Key, node_id: int = 0, trip: int = 0) -> None:
        self.key = key
        self.encoder = Encoder(node_id)
        self.trip = -1
        self.set_trip(trip)

    def set_trip(self, trip: int) -> bool:
        """Build FVs in ``trip`` from now on (every counter starts again at ``trip << 32``); True when it changed."""
        if trip == self.trip:
            return False
        self.trip = trip
        self._fv = {name: FreshnessCounter(trip_fv(trip, 0)) for name in SECURED}
        return True

    def trip_fv(self, count: int) -> int:
        """The FV of an explicitly counted stream (the sensor samples: count = sample number) in this trip."""
        return trip_fv(self.trip, count)

    def authenticate(self, name: str, frames: Sequence[can.Message], *, fv: int | None = None,
                     timestamp_s: float = 0.0) -> can.Message:
        """The SecOcAuth frame of ``frames`` (the secured message ``name`` and what it carries along)."""
        if name not in SECURED:
            raise ValueError(f"{name!r} is not a secured message; secured: {', '.join(SECURED)}")
        if name == SYNC_MESSAGE:
            fv = trip_fv(self.trip, 0)
        elif fv is None:
            fv = self._fv[name].next()
        else:
            fv = check_fv(fv)
        return self.encoder.encode(AUTH_MESSAGE, {
            "secured_message": SECURED[name], "freshness": self.trip if name == SYNC_MESSAGE else truncate(fv),
            "mac": self.key.mac(authenticated_data(frames, fv)),
        }, timestamp_s=timestamp_s)

    def secure(self, name: str, frame: can.Message, timestamp_s: float = 0.0) -> list[can.Message]:
        """``[frame, its SecOcAuth]`` for a one-frame secured message."""
        return [frame, self.authenticate(name, [frame], timestamp_s=timestamp_s)]


@dataclass
class SecOcStats:
    """authenticated: secured messages handed on. unauthenticated: SecOcAuth frames matching none of the
    pending frames (bad MAC, replayed freshness) or naming no secured message. orphaned: SecOcAuth frames
    with nothing pending. unanswered: secured frames pushed out of the pending queue, or forgotten,
    without an authenticator."""

    authenticated: int = 0
    unauthenticated: int = 0
    orphaned: int = 0
    unanswered: int = 0


class SecOcReceiver:
    """Checks SecOcAuth frames against the secured frames waiting for them (see the module docstring).

    key: the deployment key; None trusts every MAC and checks only the freshness — for an offline
    replay of a recording whose key is gone, never on a bus. trip: the trip every FV must lie in
    (``set_trip``). A trip sync (``SYNC_MESSAGE``) authenticates with FV = its trip << 32 and only when
    that trip is not below ``trip`` (an older sync is a replay); ``synced_trip`` is the last one authenticated.
    """

    def __init__(self, key: Key | None, trip: int = 0) -> None:
        self.key = key
        self.trip = trip
        self.synced_trip: int | None = None
        self.stats = SecOcStats()
        self.last_fv: dict[str, int | None] = {name: None for name in SECURED}
        self._pending: dict[str, deque[tuple[can.Message, ...]]] = {name: deque() for name in SECURED}
        self.unauthenticated_by: dict[str, int] = {name: 0 for name in SECURED}
        self.rejected = False

    def offer(self, name: str, frames: Sequence[can.Message | DecodedFrame]) -> None:
        """A secured message ``name`` (its frames) arrived; it waits for its authenticator."""
        queue = self._pending[name]
        if len(queue) >= PENDING_FRAMES:
            queue.popleft()
            self.stats.unanswered += 1
        queue.append(tuple(frames))

    def verify(self, auth: DecodedFrame) -> tuple[str, tuple[can.Message | DecodedFrame, ...]] | None:
        """The secured message (name, frames) ``auth`` authenticates, or None (counted) when it authenticates none.

        ``rejected`` tells the two Nones apart: True when frames were waiting and none matched (an attack).
        """
        self.rejected = False
        name = SECURED_NAMES.get(int(auth.signals["secured_message"]))
        if name is None:
            self.rejected = True
            self.stats.unauthenticated += 1
            return None
        queue = self._pending[name]
        if not queue:
            self.stats.orphaned += 1
            return None
        lsb = int(auth.signals["freshness"])
        if name == SYNC_MESSAGE:
            fv = trip_fv(lsb, 0) if lsb >= self.trip else None
        else:
            fv = reconstruct_in_trip(self.last_fv[name], lsb, self.trip)
        mac = int(auth.signals["mac"])
        for i in range(len(queue) - 1, -1, -1) if fv is not None else ():
            frames = queue[i]
            if self.key is None or self.key.mac(authenticated_data(frames, fv)) == mac:
                del queue[i]
                self.last_fv[name] = fv
                if name == SYNC_MESSAGE:
                    self.synced_trip = trip_of(fv)
                self.stats.authenticated += 1
                return name, frames
        self.rejected = True
        self.stats.unauthenticated += 1
        self.unauthenticated_by[name] += 1
        return None

    def set_trip(self, trip: int) -> bool:
        """Accept FVs of ``trip`` only from now on: every stream starts afresh in it; True when it changed."""
        if trip == self.trip:
            return False
        self.trip = trip
        for name in SECURED:
            if name != SYNC_MESSAGE:
                self.forget(name)
        return True

    def forget(self, name: str) -> None:
        """Start stream ``name`` afresh (after an authenticated reset): its FV and pending frames."""
        self.last_fv[name] = None
        self.stats.unanswered += len(self._pending[name])
        self._pending[name].clear()


class TripFollower:
    """A sender that follows the controller's trip sync (the host; ``PlantNode`` has its own): ``on_frame`` with
    the arm's HeartbeatController and SecOcAuth frames; an authenticated sync moves ``sender`` to its trip.

    ``last_trip``: the last trip seen (e.g. ``NvmCounter.value`` of the follower's own page): a sync below it
    is a replay, refused (counted in ``refused``); ``on_trip(trip)`` is called with each new trip (to store it).
    """

    def __init__(self, key: Key, sender: SecOcSender, node_id: int = 0, last_trip: int = 0,
                 on_trip: Callable[[int], object] | None = None) -> None:
        self.sender = sender
        self.receiver = SecOcReceiver(key, last_trip)
        self.decoder = Decoder(node_id, (SYNC_MESSAGE, AUTH_MESSAGE))
        self.on_trip = on_trip
        self.sender.set_trip(max(self.sender.trip, last_trip))

    @property
    def refused(self) -> int:
        """Trip syncs that authenticated nothing (an older trip, a forgery)."""
        return self.receiver.unauthenticated_by[SYNC_MESSAGE]

    def on_frame(self, frame: can.Message) -> bool:
        """Take one frame; True when it moved the sender to a new trip."""
        decoded = self.decoder.decode(frame)
        if decoded is None:
            return False
        if decoded.name == SYNC_MESSAGE:
            self.receiver.offer(SYNC_MESSAGE, [frame])
            return False
        if SECURED_NAMES.get(int(decoded.signals["secured_message"])) != SYNC_MESSAGE \
                or self.receiver.verify(decoded) is None:
            return False
        trip = self.receiver.synced_trip
        self.receiver.trip = trip  # from now on a sync below it is refused
        if not self.sender.set_trip(trip):
            return False
        if self.on_trip is not None:
            self.on_trip(trip)
        return True
