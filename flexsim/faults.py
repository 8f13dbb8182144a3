"""Fault hooks for the sensor and actuator emulation, active inside a time window.

A ``Fault`` is active for ``start_s <= time_s < end_s``. Sensor faults act on the sensor's output
code (encoder counts or ADC counts), after quantisation, so a stuck sensor repeats an exact code:

- ``"stuck"``: the output freezes at the last good code (the last one delivered while no fault was
  active; the current code if there has been none). ``magnitude`` is unused.
- ``"dropout"``: no sample at all — ``SensorFaults.apply`` returns ``None`` and the sensor's
  ``read`` passes it on, so the caller sends no frame (a drive sees a missing sample and its
  sensor timeout fires). It wins over every other active fault. ``magnitude`` is unused.
- ``"noise_burst"``: adds Gaussian noise, standard deviation ``magnitude`` counts, rounded to
  whole counts. The noise comes from the fault's own generator, seeded, so a burst does not shift
  the sensor's ordinary noise stream and a run repeats exactly with the same seed.
- ``"bias"``: adds ``magnitude`` counts, rounded to whole counts.

The actuator fault ``"saturation"`` lowers the torque limit to ``magnitude`` N*m while active.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

FaultKind = Literal["stuck", "dropout", "noise_burst", "bias", "saturation"]
SENSOR_FAULT_KINDS: tuple[str, ...] = ("stuck", "dropout", "noise_burst", "bias")
ACTUATOR_FAULT_KINDS: tuple[str, ...] = ("saturation",)

_MAGNITUDE_LIMIT = 1e9
"""Largest |magnitude| accepted (counts or N*m)."""


@dataclass(frozen=True)
class Fault:
    """One fault: ``kind`` active for ``start_s <= time_s < end_s`` [s] with ``magnitude``.

    magnitude: counts for "noise_burst" (std, >= 0) and "bias" (signed); N*m for "saturation"
    (the reduced torque limit, >= 0); unused (0) for "stuck" and "dropout".
    """

    kind: FaultKind
    start_s: float
    end_s: float
    magnitude: float = 0.0

    def __post_init__(self) -> None:
        kinds = SENSOR_FAULT_KINDS + ACTUATOR_FAULT_KINDS
        if self.kind not in kinds:
            raise ValueError(f"Fault.kind = {self.kind!r} is not allowed; choose one of {', '.join(kinds)}")
        for name in ("start_s", "end_s", "magnitude"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"Fault.{name} = {value!r} is not a finite number")
        if not 0.0 <= self.start_s < self.end_s:
            raise ValueError(
                f"Fault.end_s = {self.end_s!r} with start_s = {self.start_s!r} is not allowed; "
                f"allowed 0 <= start_s < end_s"
            )
        low = -_MAGNITUDE_LIMIT if self.kind == "bias" else 0.0
        if not low <= self.magnitude <= _MAGNITUDE_LIMIT:
            raise ValueError(
                f"Fault.magnitude = {self.magnitude!r} is out of range for kind {self.kind!r}; "
                f"allowed {low} <= magnitude <= {_MAGNITUDE_LIMIT}"
            )

    def active(self, time_s: float) -> bool:
        """True when ``start_s <= time_s < end_s``."""
        return self.start_s <= time_s < self.end_s


def _check_kinds(owner: str, faults: Sequence[Fault], allowed: tuple[str, ...]) -> None:
    """Raise ``ValueError`` for a fault whose kind ``owner`` cannot apply."""
    for fault in faults:
        if fault.kind not in allowed:
            raise ValueError(f"{owner}: fault kind {fault.kind!r} is not allowed here; choose one of {', '.join(allowed)}")


class SensorFaults:
    """The faults of one sensor, applied to its output code; deterministic for a given ``seed``."""

    def __init__(self, faults: Sequence[Fault] = (), seed: int | np.random.SeedSequence = 0) -> None:
        _check_kinds("SensorFaults", faults, SENSOR_FAULT_KINDS)
        self.faults = tuple(faults)
        self._rng = np.random.default_rng(seed)
        self._last_good: int | None = None

    def apply(self, code: int, time_s: float) -> int | None:
        """The code the sensor delivers at ``time_s`` [s] given its fault-free ``code`` (None: dropout)."""
        active = [fault for fault in self.faults if fault.active(time_s)]
        if not active:
            self._last_good = code
            return code
        kinds = {fault.kind for fault in active}
        if "dropout" in kinds:
            return None
        out = self._last_good if "stuck" in kinds and self._last_good is not None else code
        for fault in active:
            if fault.kind == "bias":
                out += round(fault.magnitude)
            elif fault.kind == "noise_burst":
                out += round(float(self._rng.normal(0.0, fault.magnitude)))
        return out


class ActuatorFaults:
    """The faults of the actuator ("saturation" only)."""

    def __init__(self, faults: Sequence[Fault] = ()) -> None:
        _check_kinds("ActuatorFaults", faults, ACTUATOR_FAULT_KINDS)
        self.faults = tuple(faults)

    def torque_limit_nm(self, time_s: float, nominal_nm: float) -> float:
        """The torque limit [N*m] at ``time_s``: the smallest active "saturation" magnitude, else nominal."""
        return min([nominal_nm] + [fault.magnitude for fault in self.faults if fault.active(time_s)])
