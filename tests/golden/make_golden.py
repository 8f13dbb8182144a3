"""Golden vectors of the C port: regenerate with ``python tests/golden/make_golden.py``.

Each case is a configuration, a step count, a scenario seed and a scenario (``scenario``,
``excursion_scenario``, ``nyquist_scenario`` or ``supervisor_scenario`` of ``firmware_model.c_golden``); the Python model
(``FixedController``) runs it and its every output is stored in ``<name>.golden`` next to
``<name>.json`` (the configuration). ``golden_runner`` and ``tests/firmware_model/test_c_port.py`` replay them
through the C. 222,000 steps in all, about two minutes of Python.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from firmware_model.c_golden import excursion_scenario, nyquist_scenario, scenario, supervisor_scenario, write_golden
from firmware_model.c_params import config_to_dict
from firmware_model.config import ENVELOPE_OFF, ControllerConfig, FixedFormats, FrictionCompensation

GOLDEN_DIR = Path(__file__).resolve().parent


def _full_state_config() -> ControllerConfig:
    """The full-state golden case's configuration (hil's design; the test side may import hil)."""
    from hil.core.configure import controller_config_for
    from hil.core.full_state import full_state_settings
    from hil.core.plant import Plant
    from hil.studies.tune import goal_plant_config

    plant = Plant(goal_plant_config(0.8, 2))
    return controller_config_for(plant, **(full_state_settings(plant, 3, 10.0) | ENVELOPE_OFF),
                                 learning_rate=0.05, weight_seed=9, init_weight_scale=0.2)


# The two-gauge learning cases' shared fields (the envelope and friction cases).
TWO_GAUGE_LEARNING = dict(
    torque_limit_nm=0.5,
    tip_gain_rad_per_count=(-2e-5, 5e-6),
    strain_offset_counts=(100, -40),
    learning_rate=0.01,
    init_weight_scale=0.2,
)

FRICTION_2GAUGE = ControllerConfig(
    **TWO_GAUGE_LEARNING,
    tip_blend=0.5,
    strain_rate_weight=0.5,
    weight_seed=6,
    friction_compensation=FrictionCompensation(
        enabled=True, coulomb_nm=0.03, static_nm=0.045, stribeck_velocity_rad_s=0.5,
        velocity_deadband_rad_s=0.1, error_deadband_rad=0.01,
    ),
    **ENVELOPE_OFF,
)
"""The friction cases' controller (friction_2gauge; friction_beam_2gauge with the beam's standstill direction)."""

# Every field that differs from a default is pinned, so changing a default does not change a case.
# The first two cases predate the observer, the extended cost and the envelope: they pin the
# paper's Tustin estimator / cost and an envelope that cannot trip, and their files are unchanged.
CASES: dict[str, tuple[ControllerConfig, int, int, object]] = {
    "default": (
        ControllerConfig(
            torque_limit_nm=0.5,
            tip_gain_rad_per_count=(-2e-5,),
            strain_offset_counts=(100,),
            learning_rate=0.002,
            init_weight_scale=0.1,
            velocity_estimator="tustin",
            cost="paper",
            **ENVELOPE_OFF,
        ),
        50_000,
        11,
        scenario,
    ),
    "filtered_2gauge": (
        ControllerConfig(
            encoder_counts_per_rev=10_000,
            tip_gain_rad_per_count=(-1.5e-5, 4e-6),
            strain_offset_counts=(-250, 31),
            velocity_estimator="filtered",
            velocity_weight="2s/T",
            cost="paper",
            **ENVELOPE_OFF,
            torque_limit_nm=0.5,
            c1b=0.5,
            c2b=-0.7,
            hidden_units=5,
            learning_rate=0.05,
            weight_seed=7,
            init_weight_scale=0.5,
            formats=FixedFormats(weight_frac_bits=20, master_frac_bits=48, signal_frac_bits=16, preact_frac_bits=12),
        ),
        30_000,
        12,
        scenario,
    ),
    "truth_4gauge": (
        ControllerConfig(
            period_s=0.001,
            torque_limit_nm=2.0,
            init_weight_scale=0.1,
            encoder_counts_per_rev=4096,
            tip_gain_rad_per_count=(1e-5, -2e-5, 3e-6, 0.0),
            strain_offset_counts=(0, 12, -12, 32767),
            tip_source="truth",
            hidden_units=12,
            learning_rate=0.01,
            weight_seed=3,
            q=3.0,
            r=0.1,
            s=0.05,
            velocity_observer_hz=40.0,
            tip_blend=0.6,
            strain_rate_weight=0.5,
            c3b=-0.8,
            **ENVELOPE_OFF,
            formats=FixedFormats(weight_frac_bits=26, master_frac_bits=50, signal_frac_bits=24, preact_frac_bits=20),
        ),
        20_000,
        13,
        scenario,
    ),
    "envelope_2gauge": (
        ControllerConfig(
            **TWO_GAUGE_LEARNING,
            tip_blend=0.3,
            strain_rate_weight=2.0,
            c3b=0.6,
            weight_seed=5,
            envelope_strain_counts=30000,
        ),
        30_000,
        14,
        excursion_scenario,
    ),
    "tustin_nyquist": (
        ControllerConfig(
            velocity_estimator="tustin",
            tip_gain_rad_per_count=(-2e-5,),
            strain_offset_counts=(0,),
            learning_rate=0.005,
            init_weight_scale=0.2,
            weight_seed=2,
            strain_rate_weight=0.1,
            **ENVELOPE_OFF,
        ),
        20_000,
        15,
        nyquist_scenario,
    ),
    # The friction feed-forward on (firmware_model/friction_comp.py): the toy plant's hub velocities (~1 rad/s)
    # and setpoints (+-0.16 rad) sweep both ramps and the Stribeck curve; the random and extreme segments
    # saturate the sum of learned torque and feed-forward.
    "friction_2gauge": (
        FRICTION_2GAUGE,
        20_000,
        16,
        scenario,
    ),
    # The "beam" standstill direction (friction_comp.standstill_sign_q15): the same plant and friction, the sign
    # below dv from learned torque + k (tip - hub), dtau = 0.1 Ts; the toy plant's deflections sweep the ramp.
    "friction_beam_2gauge": (
        dataclasses.replace(FRICTION_2GAUGE, weight_seed=7, friction_compensation=dataclasses.replace(
            FRICTION_2GAUGE.friction_compensation, standstill_direction="beam", deflection_gain_nm_per_rad=0.35,
            torque_deadband_nm=0.0045)),
        20_000,
        17,
        scenario,
    ),
    "supervisor_2gauge": (  # tight supervisor bounds: it trips, falls back, meets corrupted snapshots
        ControllerConfig(
            tip_gain_rad_per_count=(-2e-5, 6e-6),
            strain_offset_counts=(40, -60),
            learning_rate=0.05,
            init_weight_scale=0.2,
            weight_seed=6,
            tip_blend=0.7,
            strain_rate_weight=0.2,
            supervisor_weight_norm_max=1.6,
            supervisor_cost_rise_max=0.02,
            supervisor_cost_tau_s=0.1,
            supervisor_snapshot_s=0.4,
            **ENVELOPE_OFF,
        ),
        20_000,
        16,
        supervisor_scenario,
    ),
    "supervisor_law": (  # the same, with the fixed-gain law commanding after each trip
        ControllerConfig(
            tip_gain_rad_per_count=(-2e-5,),
            strain_offset_counts=(-30,),
            learning_rate=0.05,
            init_weight_scale=0.2,
            weight_seed=8,
            supervisor_weight_norm_max=1.6,
            supervisor_cost_rise_max=0.02,
            supervisor_cost_tau_s=0.1,
            supervisor_snapshot_s=0.4,
            supervisor_fallback="fixed_gain",
            fallback_kp_nm_per_rad=1.2,
            fallback_kd_nm_s_per_rad=0.15,
            fallback_ks_nm_s_per_count=-2e-6,
            **ENVELOPE_OFF,
        ),
        12_000,
        17,
        supervisor_scenario,
    ),
    # The full-state cost (firmware_model/observer.py): the observer-based design of hil.core.full_state for the
    # 0.8-m goal beam with two gauges and three flexible modes (8 states, every input slot it can take), on the
    # toy plant's random and extreme segments.
    "full_state_2gauge": (_full_state_config(), 20_000, 18, scenario),
}


def write_case(name: str) -> None:
    """Write ``<name>.json`` and ``<name>.golden`` for one case."""
    config, steps, seed, source = CASES[name]
    (GOLDEN_DIR / f"{name}.json").write_text(json.dumps(config_to_dict(config), indent=2) + "\n")
    write_golden(GOLDEN_DIR / f"{name}.golden", config, None, steps, seed, source=source)


if __name__ == "__main__":
    for case in sys.argv[1:] or CASES:
        write_case(case)
        print(f"wrote {case}")
