"""Plain JSON values from dataclass dicts, tuples and numpy scalars (summaries, logs, reports)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np


def to_json_value(value: Any) -> Any:
    """``value`` made JSON-ready: tuples as lists, numpy scalars as Python numbers, other leaves as str."""
    if isinstance(value, dict):
        return {str(k): to_json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json_value(v) for v in value]
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def json_or_text(text: str) -> Any:
    """A metadata value as stored by ``RunLog.add_metadata``: JSON text parsed, a plain string kept."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text
