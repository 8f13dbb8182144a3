"""A realistic bench: the non-idealities of a small servo drive and a bridge amplifier, as one preset.

Every flexsim default is ideal (no dry friction, exact torque constant, exact gauge gain, no
offset drift). ``realistic_bench()`` gives typical values for a bring-up on a real bench; the
sources of the numbers are in ``docs/model.md`` ("Friction, drive and gauge errors").
``BenchPreset.beam`` applies the hub-side part to a ``BeamParams``; the actuator and gauge parts
are read by whoever builds the actuator and the gauges (``hil.core.plant``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from flexsim.params import BeamParams
from flexsim.validate import check_range

COULOMB_FRACTION_OF_LIMIT = 0.03
"""Coulomb friction of the preset as a fraction of the drive's torque limit [-]."""

STATIC_OVER_COULOMB = 1.3
"""Static (breakaway) over Coulomb friction of the preset [-]."""

STRIBECK_VELOCITY_RAD_S = 0.05
"""Stribeck velocity of the preset [rad/s]."""

TORQUE_CONSTANT_SCALE = 0.95
"""Delivered / commanded torque of the preset: the torque constant 5 % below its nameplate value [-]."""

GAUGE_GAIN_SCALE = 1.01
"""Real / nominal strain-chain slope of the preset: +1 % (gauge factor and amplifier gain tolerances) [-]."""

GAUGE_OFFSET_DRIFT_COUNTS_S = 0.05
"""Offset drift of the preset [counts/s]: 3 counts (0.09 microstrain) a minute at 32.768 counts/microstrain."""


@dataclass(frozen=True)
class BenchPreset:
    """Non-idealities of a bench (SI): hub dry friction, torque-constant error, gauge gain and drift.

    coulomb_friction_nm, static_friction_nm [N*m], stribeck_velocity_rad_s [rad/s]: the hub friction
    (``BeamParams`` fields of the same names). torque_constant_scale: delivered / commanded torque
    [-]. gauge_gain_scale: real / nominal gauge slope [-]. gauge_offset_drift_counts_s: [counts/s].
    """

    coulomb_friction_nm: float
    static_friction_nm: float
    stribeck_velocity_rad_s: float
    torque_constant_scale: float
    gauge_gain_scale: float
    gauge_offset_drift_counts_s: float

    def __post_init__(self) -> None:
        check_range("BenchPreset", "coulomb_friction_nm", self.coulomb_friction_nm, 0.0, 1e3)
        check_range("BenchPreset", "static_friction_nm", self.static_friction_nm, float(self.coulomb_friction_nm), 1e3)
        check_range("BenchPreset", "stribeck_velocity_rad_s", self.stribeck_velocity_rad_s, 1e-6, 1e3)
        check_range("BenchPreset", "torque_constant_scale", self.torque_constant_scale, 0.5, 2.0)
        check_range("BenchPreset", "gauge_gain_scale", self.gauge_gain_scale, 0.5, 2.0)
        check_range("BenchPreset", "gauge_offset_drift_counts_s", self.gauge_offset_drift_counts_s, -1e3, 1e3)

    def beam(self, params: BeamParams) -> BeamParams:
        """``params`` with this preset's hub friction."""
        return replace(
            params,
            coulomb_friction_nm=self.coulomb_friction_nm,
            static_friction_nm=self.static_friction_nm,
            stribeck_velocity_rad_s=self.stribeck_velocity_rad_s,
        )


def realistic_bench(torque_limit_nm: float = 2.0) -> BenchPreset:
    """Typical values for a small servo bench whose drive limits the torque to ``torque_limit_nm`` [N*m].

    Coulomb friction 3 % of the limit (0.06 N*m at 2 N*m), static friction 1.3 times that, Stribeck
    velocity 0.05 rad/s, torque constant 5 % low, gauge slope 1 % high, offset drift 0.05 counts/s.
    """
    check_range("realistic_bench", "torque_limit_nm", torque_limit_nm, 1e-6, 1e4)
    coulomb_nm = COULOMB_FRACTION_OF_LIMIT * torque_limit_nm
    return BenchPreset(
        coulomb_friction_nm=coulomb_nm,
        static_friction_nm=STATIC_OVER_COULOMB * coulomb_nm,
        stribeck_velocity_rad_s=STRIBECK_VELOCITY_RAD_S,
        torque_constant_scale=TORQUE_CONSTANT_SCALE,
        gauge_gain_scale=GAUGE_GAIN_SCALE,
        gauge_offset_drift_counts_s=GAUGE_OFFSET_DRIFT_COUNTS_S,
    )
