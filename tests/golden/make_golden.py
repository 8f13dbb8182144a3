"""Golden vectors of the C port: regenerate with ``python tests/golden/make_golden.py``.

Each case is a configuration, a step count and a scenario seed; the Python model
(``FixedController``) runs ``firmware_model.c_export.scenario`` and its every output is
stored in ``<name>.golden`` next to ``<name>.json`` (the configuration). ``golden_runner``
and ``tests/firmware_model/test_c_port.py`` replay them through the C. 100,000 steps in all, about a
minute of Python.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from firmware_model.c_export import config_to_dict, write_golden
from firmware_model.config import ControllerConfig, FixedFormats

GOLDEN_DIR = Path(__file__).resolve().parent

# Every field that differs from a default is pinned, so changing a default does not change a case.
CASES: dict[str, tuple[ControllerConfig, int, int]] = {
    "default": (
        ControllerConfig(
            torque_limit_nm=0.5,
            tip_gain_rad_per_count=(-2e-5,),
            strain_offset_counts=(100,),
            learning_rate=0.002,
            init_weight_scale=0.1,
        ),
        50_000,
        11,
    ),
    "filtered_2gauge": (
        ControllerConfig(
            encoder_counts_per_rev=10_000,
            tip_gain_rad_per_count=(-1.5e-5, 4e-6),
            strain_offset_counts=(-250, 31),
            velocity_estimator="filtered",
            velocity_weight="2s/T",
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
            formats=FixedFormats(weight_frac_bits=26, master_frac_bits=50, signal_frac_bits=24, preact_frac_bits=20),
        ),
        20_000,
        13,
    ),
}


def write_case(name: str) -> None:
    """Write ``<name>.json`` and ``<name>.golden`` for one case."""
    config, steps, seed = CASES[name]
    (GOLDEN_DIR / f"{name}.json").write_text(json.dumps(config_to_dict(config), indent=2) + "\n")
    write_golden(GOLDEN_DIR / f"{name}.golden", config, None, steps, seed)


if __name__ == "__main__":
    for case in sys.argv[1:] or CASES:
        write_case(case)
        print(f"wrote {case}")
