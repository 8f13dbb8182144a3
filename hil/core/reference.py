"""Reference (desired tip angle) profiles, parsed from a short spec string.

Specs:
  ``step:A``          0 before t = 0, then A rad.
  ``square:A:P``      A rad for the first half of each period P s, 0 rad for the second half
                      (steps 0 -> A at t = 0, A -> 0 at P/2, ...). Step amplitude A.
  ``file:PATH``       a CSV of ``time_s,angle_rad`` rows (header optional), linearly interpolated,
                      held constant outside its time span; a step is two rows with the same time.

``default_reference(length_m)`` is the profile used when none is given: 0.5 rad steps long
enough to settle — 10-s steps (``square:0.5:20``) up to ``LONG_BEAM_M``, 20-s steps
(``square:0.5:40``) beyond, where the first mode is slower and the learned law settles later.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


LONG_BEAM_M = 1.4
"""Beams longer than this [m] get 20-s steps by default; up to it, 10-s steps."""
DEFAULT_STEP_RAD = 0.5
"""Step amplitude of the default reference [rad]."""


def default_reference(length_m: float) -> str:
    """The default reference spec for a beam of ``length_m`` [m]: ``square:0.5:20`` up to 1.4 m, else ``square:0.5:40``."""
    period_s = 20 if length_m <= LONG_BEAM_M else 40
    return f"square:{DEFAULT_STEP_RAD:g}:{period_s}"


@dataclass(frozen=True)
class Reference:
    """A desired tip-angle profile ``angle_rad(t)`` with its nominal step amplitude (rad)."""

    spec: str
    times_s: np.ndarray
    angles_rad: np.ndarray
    period_s: float | None

    def angle_rad(self, time_s: float) -> float:
        """Desired tip angle at ``time_s`` (rad)."""
        if self.period_s is not None:
            phase = time_s % self.period_s
            return float(self.angles_rad[0] if phase < self.period_s / 2 else self.angles_rad[1])
        return float(np.interp(time_s, self.times_s, self.angles_rad))

    @property
    def step_amplitude_rad(self) -> float:
        """Largest jump of the profile (rad): the scale for relative metrics."""
        if self.period_s is not None:
            return abs(float(self.angles_rad[0] - self.angles_rad[1]))
        values = np.concatenate(([0.0], self.angles_rad))
        return float(np.max(values) - np.min(values))


def parse_reference(spec: str) -> Reference:
    """Parse a reference spec (see module docstring); ``ValueError`` names what is wrong."""
    if not isinstance(spec, str):
        raise ValueError(f"reference = {spec!r} must be a string: step:A, square:A:P or file:PATH")
    kind, _, rest = spec.partition(":")
    if kind == "step":
        amplitude = _number(spec, "amplitude_rad", rest, -math.pi, math.pi)
        return Reference(spec, np.array([0.0, 0.0]), np.array([0.0, amplitude]), None)
    if kind == "square":
        parts = rest.split(":")
        if len(parts) != 2:
            raise ValueError(f"reference {spec!r}: square needs square:AMPLITUDE_RAD:PERIOD_S")
        amplitude = _number(spec, "amplitude_rad", parts[0], -math.pi, math.pi)
        period = _number(spec, "period_s", parts[1], 0.05, 1e5)
        return Reference(spec, np.array([0.0]), np.array([amplitude, 0.0]), period)
    if kind == "file":
        return _from_file(spec, Path(rest))
    raise ValueError(f"reference {spec!r}: unknown kind {kind!r}; use step:A, square:A:P or file:PATH")


def _number(spec: str, name: str, text: str, low: float, high: float) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"reference {spec!r}: {name} = {text!r} is not a number") from None
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f"reference {spec!r}: {name} = {value} is out of range; allowed {low} <= {name} <= {high}")
    return value


def _from_file(spec: str, path: Path) -> Reference:
    if not path.is_file():
        raise ValueError(f"reference {spec!r}: file {str(path)!r} does not exist")
    rows = [line.split(",") for line in path.read_text().splitlines() if line.strip()]
    if rows and not _is_number(rows[0][0]):
        rows = rows[1:]
    try:
        table = np.array([[float(r[0]), float(r[1])] for r in rows])
    except (ValueError, IndexError):
        raise ValueError(f"reference {spec!r}: every row must be time_s,angle_rad") from None
    if len(table) < 1 or np.any(np.diff(table[:, 0]) < 0) or not np.all(np.isfinite(table)):
        raise ValueError(f"reference {spec!r}: needs at least one row, finite values, non-decreasing time_s")
    return Reference(spec, table[:, 0], table[:, 1], None)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
