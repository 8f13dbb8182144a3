"""Fill a controller's configuration from the plant it will drive.

The firmware may not import the model, so the numbers it needs from it — encoder resolution,
strain-to-tip gains per ADC count, gauge offsets, input scales — are computed here and handed
over in ``ControllerConfig``, as a drive's commissioning tool would write them to flash.
"""

from __future__ import annotations

import dataclasses
import math

from firmware_model.config import ControllerConfig
from flexsim.gauge import tip_gains
from hil.core.plant import Plant

DEFLECTION_SCALE_RAD = 0.05
"""Tip deflection (tip - hub angle) [rad] that maps to the strain input's full scale."""


def controller_config_for(plant: Plant, **settings) -> ControllerConfig:
    """A ``ControllerConfig`` for ``plant``; ``settings`` set the other fields (gains, rates, ...).

    Derived from the plant: period, torque limit, encoder counts per revolution, per-gauge
    ``tip_gain_rad_per_count = g_i / counts_per_strain_i`` (``flexsim.gauge.tip_gains``), gauge
    offsets, and the strain / strain-rate input scales (``DEFLECTION_SCALE_RAD`` of deflection,
    and that deflection oscillating at the first natural frequency).
    """
    gains = tip_gains(plant.model)
    per_count = tuple(float(g / gauge.counts_per_strain) for g, gauge in zip(gains, plant.gauges))
    strain_scale = DEFLECTION_SCALE_RAD / abs(per_count[0])
    first_mode_rad_s = 2.0 * math.pi * float(plant.model.natural_frequencies_hz[0])
    derived = {
        "period_s": plant.config.period_s,
        "torque_limit_nm": plant.config.torque_limit_nm,
        "encoder_counts_per_rev": plant.encoder.counts_per_rev,
        "tip_gain_rad_per_count": per_count,
        "strain_offset_counts": tuple(g.offset_counts for g in plant.gauges),
        "strain_scale_counts": strain_scale,
        "strain_rate_scale_counts_s": strain_scale * first_mode_rad_s,
    }
    known = {f.name for f in dataclasses.fields(ControllerConfig)}
    unknown = set(settings) - known
    if unknown:
        raise ValueError(f"unknown controller setting(s): {', '.join(sorted(unknown))}")
    return ControllerConfig(**(derived | settings))
