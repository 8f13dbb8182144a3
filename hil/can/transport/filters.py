"""Receive filters with python-can's rule, compiled for the UDS broker's fan-out.

A filter list is python-can's ``can_filters``: dicts with ``can_id``, ``can_mask`` and an
optional ``extended``. A frame passes when it matches at least one filter
(``id & can_mask == can_id & can_mask``, and ``is_extended_id == extended`` when that key is
given); ``None`` or an empty list passes everything. SocketCAN applies the same rule in the
kernel (``CAN_RAW_FILTER``); the broker applies it per client before a frame is queued, so a
filtered client is never woken by a frame it did not ask for.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

EXTENDED_ID_MAX = 0x1FFFFFFF
STANDARD_ID_COUNT = 0x800
ANY_FORMAT = -1
"""``extended`` code of a filter that matches standard and extended frames alike."""


def check_filters(filters: Sequence[Mapping[str, object]] | None) -> list[tuple[int, int, int]]:
    """``(can_id, can_mask, extended)`` triples of ``filters`` (extended: 0, 1 or ``ANY_FORMAT``).

    Raises ``ValueError`` naming the filter and the key when a value is not an integer in
    0..0x1FFFFFFF (``extended``: a bool) or a filter is not a mapping.
    """
    triples = []
    for i, entry in enumerate(filters or ()):
        if not isinstance(entry, Mapping):
            raise ValueError(f"can_filters[{i}] = {entry!r} is not a mapping with can_id and can_mask")
        values = []
        for key in ("can_id", "can_mask"):
            value = entry.get(key)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= EXTENDED_ID_MAX:
                raise ValueError(f"can_filters[{i}].{key} = {value!r} is out of range; "
                                 f"allowed an integer 0 <= {key} <= 0x{EXTENDED_ID_MAX:X}")
            values.append(value)
        extended = entry.get("extended")
        if extended is not None and not isinstance(extended, bool):
            raise ValueError(f"can_filters[{i}].extended = {extended!r} is not allowed; allowed True, False or absent")
        triples.append((values[0], values[1], ANY_FORMAT if extended is None else int(extended)))
    return triples


class FrameFilter:
    """One client's compiled filter list: ``matches(arbitration_id, extended)``.

    Standard ids are looked up in a 2048-entry table built once; extended ids run through the
    filters that admit extended frames. ``passes_all`` is True for an empty list.
    """

    def __init__(self, triples: Sequence[tuple[int, int, int]]) -> None:
        self.triples = tuple(triples)
        self.passes_all = not self.triples
        standard = [(i, m) for i, m, ext in self.triples if ext != 1]
        self._extended = tuple((i, m) for i, m, ext in self.triples if ext != 0)
        self._standard = bytes(self.passes_all or any((i ^ fid) & m == 0 for i, m in standard)
                               for fid in range(STANDARD_ID_COUNT))

    def matches(self, arbitration_id: int, extended: bool) -> bool:
        """True when a frame with this id and format passes the filter list."""
        if not extended:
            return bool(self._standard[arbitration_id & (STANDARD_ID_COUNT - 1)])
        return self.passes_all or any((i ^ arbitration_id) & m == 0 for i, m in self._extended)
