"""How a figure reads on a terminal: with the precision it has, and an absent one as ``—`` with its reason.

The JSON of the same figures keeps an absent one as ``null`` beside a ``<key>_reason`` string
(``docs/verdict.md``, "Absent figures"); ``absent`` is the terminal form of that pair.
"""

from __future__ import annotations

import math

ABSENT = "—"
"""What an absent figure reads as, followed by its reason in parentheses."""


def absent(reason: str | None) -> str:
    """``— (reason)`` (``—`` alone without a reason)."""
    return f"{ABSENT} ({reason})" if reason else ABSENT


def figure(value: float | None, spec: str, unit: str = "", reason: str | None = None) -> str:
    """``value`` in format ``spec`` followed by `` unit``; None or a non-finite value as ``absent(reason)``."""
    if value is None or not math.isfinite(value):
        return absent(reason)
    return f"{value:{spec}}" + (f" {unit}" if unit else "")


def time_decimals(period_s: float) -> int:
    """Decimals that show a time measured on a ``period_s`` grid [s] to one sample: 8 ms -> 3, 10 ms -> 2."""
    return max(0, math.ceil(-math.log10(period_s) - 1e-9))


def seconds(value: float | None, period_s: float, reason: str | None = None) -> str:
    """A time [s] measured on a ``period_s`` grid, to one sample (``7.784 s``); absent as ``absent(reason)``."""
    return figure(value, f".{time_decimals(period_s)}f", "s", reason)
