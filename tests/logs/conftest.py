"""A short lock-step HIL run shared by the log tests (replay, capture export)."""

import pytest

from hil.logs.mcap_log import RunLog
from hil.rig.run import run_hil
from hil.rig.scenario import scenario_from_dict, with_overrides

HIL_RUN = {"name": "replay", "controller": "fixed", "duration_s": 2.0, "timing": "lockstep", "plant": {"seed": 5},
           "reference": "square:0.5:1"}


@pytest.fixture(scope="session")
def hil_mcap(tmp_path_factory):
    """The run in 4 kB chunks (many, as an hour-long run has), so a cut of the file falls inside its frames."""
    out = tmp_path_factory.mktemp("hil")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(RunLog.__init__, "__kwdefaults__", {"chunk_size_bytes": 4096, "flush_interval_s": 1.0})
        return run_hil(scenario_from_dict(with_overrides(HIL_RUN)), f"uds:{out / 'bus.sock'}", out / "run").mcap


@pytest.fixture(scope="session")
def hil_run():
    """The scenario data of ``hil_mcap``."""
    return dict(HIL_RUN)
