"""SecOC freshness values: a 64-bit counter per secured stream, sent truncated, rebuilt on receipt.

The sender keeps a 64-bit freshness value (FV) per secured message and puts its
``WIRE_BITS`` least significant bits in the SecOcAuth frame; the MAC covers the whole FV. The
receiver rebuilds the FV as the smallest value above the last *authenticated* one whose low bits
match (``reconstruct``), checks the MAC with it, and moves its state only when the MAC holds
(AUTOSAR SecOC: resynchronise only on an authenticated message). A replayed frame rebuilds to an
FV above the one it was made with, so its MAC fails; up to ``2**WIRE_BITS - 1`` frames may be lost
in a row before the sender's FV can no longer be reached.
"""

from __future__ import annotations

WIRE_BITS = 16
"""Bits of the FV on the wire (SecOcAuth ``freshness``)."""
FV_BITS = 64
FV_MAX = (1 << FV_BITS) - 1
TRIP_SHIFT = 32
"""An FV is ``trip << TRIP_SHIFT | count``: the freshness master's trip counter above a 32-bit message count
(``hil.can.freshness_store``; trip 0: a controller without a trip counter, the FVs of protocol version 3)."""
COUNT_MASK = (1 << TRIP_SHIFT) - 1


def check_fv(value: int, name: str = "freshness value") -> int:
    """``value`` if it is an int in 0..2**64 - 1, else ``ValueError`` naming the range."""
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= FV_MAX:
        raise ValueError(f"{name} = {value!r} is out of range; allowed 0 <= {name} <= 2**64 - 1")
    return value


def truncate(fv: int, bits: int = WIRE_BITS) -> int:
    """The ``bits`` least significant bits of ``fv`` (what goes on the wire)."""
    return check_fv(fv) & ((1 << bits) - 1)


def reconstruct(last: int | None, lsb: int, bits: int = WIRE_BITS) -> int:
    """The smallest FV above ``last`` (None: nothing authenticated yet, any FV >= 0) whose low ``bits`` are ``lsb``."""
    if not 0 <= lsb < 1 << bits:
        raise ValueError(f"lsb = {lsb!r} is out of range; allowed 0 <= lsb < 2**{bits}")
    if last is None:
        return lsb
    modulus = 1 << bits
    candidate = (last & ~(modulus - 1)) | lsb
    if candidate <= last:
        candidate += modulus
    return candidate


def trip_fv(trip: int, count: int) -> int:
    """The FV of message ``count`` (0..2**32 - 1) in trip ``trip``."""
    if not 0 <= count <= COUNT_MASK:
        raise ValueError(f"count = {count!r} is out of range; allowed 0 <= count <= 2**32 - 1")
    return check_fv((trip << TRIP_SHIFT) | count, "trip")


def trip_of(fv: int) -> int:
    """The trip counter an FV was made in."""
    return fv >> TRIP_SHIFT


def reconstruct_in_trip(last: int | None, lsb: int, trip: int, bits: int = WIRE_BITS) -> int | None:
    """``reconstruct`` with nothing authenticated yet meaning "any FV of trip ``trip``"; None when the FV
    rebuilt falls outside that trip (an FV of another trip never authenticates)."""
    fv = reconstruct(last, lsb, bits) if last is not None else trip_fv(trip, 0) | lsb
    return fv if trip_of(fv) == trip else None


class FreshnessCounter:
    """A sender's FV of one secured message: ``next()`` gives 1, 2, 3, ... (never wraps in 2**64 messages)."""

    def __init__(self, start: int = 0) -> None:
        self.value = check_fv(start, "start")

    def next(self) -> int:
        """The FV of the next message."""
        if self.value >= FV_MAX:
            raise OverflowError("freshness value exhausted; a new key is needed")
        self.value += 1
        return self.value
