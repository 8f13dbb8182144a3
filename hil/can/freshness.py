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
