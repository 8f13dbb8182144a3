"""Range checks shared by the flexsim classes: ``ValueError`` naming owner, field, value and range."""

from __future__ import annotations

import math


def check_range(owner: str, name: str, value: object, low: float, high: float) -> None:
    """Raise ``ValueError`` unless ``value`` is a finite real number with ``low <= value <= high``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} = {value!r} is not a finite number; allowed {low} <= {name} <= {high}")
    if not low <= value <= high:
        raise ValueError(f"{owner}.{name} = {value!r} is out of range; allowed {low} <= {name} <= {high}")


def check_integer(owner: str, name: str, value: object, low: int, high: int) -> None:
    """Raise ``ValueError`` unless ``value`` is an int (not a bool) with ``low <= value <= high``."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{owner}.{name} = {value!r} is not allowed; allowed an integer {low} <= {name} <= {high}")
