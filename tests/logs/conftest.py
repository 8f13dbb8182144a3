"""A short lock-step HIL run shared by the log tests (replay, capture export)."""

import pytest

from hil.rig.run import run_hil
from hil.rig.scenario import scenario_from_dict, with_overrides

HIL_RUN = {"name": "replay", "controller": "fixed", "duration_s": 2.0, "timing": "lockstep", "plant": {"seed": 5}}


@pytest.fixture(scope="session")
def hil_mcap(tmp_path_factory):
    out = tmp_path_factory.mktemp("hil")
    return run_hil(scenario_from_dict(with_overrides(HIL_RUN)), f"uds:{out / 'bus.sock'}", out / "run").mcap


@pytest.fixture(scope="session")
def hil_run():
    """The scenario data of ``hil_mcap``."""
    return dict(HIL_RUN)
