"""A short lock-step HIL run shared by the log tests (replay, capture export)."""

import pytest

from hil.logs.mcap_log import RunLog
from hil.rig.run import run_hil
from hil.rig.scenario import scenario_from_dict, with_overrides

HIL_RUN = {"name": "replay", "controller": "fixed", "duration_s": 2.0, "timing": "lockstep", "plant": {"seed": 5},
           "reference": "square:0.5:1"}


@pytest.fixture(scope="session")
def hil_result(tmp_path_factory):
    """The run in 4 kB chunks (many, as an hour-long run has), so a cut of the file falls inside its frames."""
    out = tmp_path_factory.mktemp("hil")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(RunLog.__init__, "__kwdefaults__", {"chunk_size_bytes": 4096, "flush_interval_s": 1.0})
        return run_hil(scenario_from_dict(with_overrides(HIL_RUN)), f"uds:{out / 'bus.sock'}", out / "run")


@pytest.fixture(scope="session")
def hil_mcap(hil_result):
    """The MCAP of ``hil_result``."""
    return hil_result.mcap


@pytest.fixture(scope="session")
def hil_run():
    """The scenario data of ``hil_mcap``."""
    return dict(HIL_RUN)


DEPLOY_NODE = 4
"""The drive's node id in the deploy runs (odrive and cia402)."""


SETTINGS = {"learning_rate": 0.04, "sensor_timeout_s": 0.5}
"""The odrive run's settings file's [controller] on top of the shipped tuned entry; the cia402 run keeps the tuned
table."""
SETTINGS_TORQUE_LIMIT_NM = 1.5


def run_deploy(out, profile: str, duration_s: float = 2.0, settings: bool = False, learning: bool = True,
               fault_at_s: float | None = None):
    """``deploy run`` for ``duration_s`` against the profile's emulated drive (``flexlink plant --drive PROFILE`` in
    its own process, UDS broker) as tests/rig/test_deploy.py runs it, with a settings file (``SETTINGS``,
    ``SETTINGS_TORQUE_LIMIT_NM``) or without, learning on or off, the drive faulting at ``fault_at_s`` [s of plant
    time] or never: (summary, the plant's per-sample records)."""
    import json
    import subprocess
    import sys

    from flexsim.params import BeamParams
    from hil.can.transport import open_bus, start_broker
    from hil.core.plant import PlantConfig
    from hil.core.settings_file import ControllerSettings, dump_settings, load_settings
    from hil.core.tuning_table import with_tuned
    from hil.nodes.step_log import read_step_log, step_log_path
    from hil.rig.deploy import Limits, deploy_run
    from hil.rig.scenario import with_settings

    drive_table = {"profile": profile, "node_id": DEPLOY_NODE} | ({} if fault_at_s is None else {"fault_at_s": fault_at_s})
    # the mechanics under test, not the timing: a sensor timeout and frame age this loaded test machine meets
    data = {"name": "deploy", "duration_s": duration_s, "drive": drive_table, "reference": "square:0.05:1",
            "controller_settings": {"sensor_timeout_s": 0.5, "learning_enabled": learning}}
    settings_file = None
    if not settings:  # at most the emulated CiA 402 drive's own 1 N*m (0x6072 x 0x6076): deploy run refuses more
        data["plant"] = {"torque_limit_nm": 1.0}
    if settings:
        plant, tuned, _ = with_tuned(PlantConfig(), SETTINGS)
        settings_file = dump_settings(ControllerSettings(BeamParams(), tuned, plant.gauge_xi, SETTINGS_TORQUE_LIMIT_NM),
                                      out / "settings.toml", comment="deploy test")
        data = with_settings(data, load_settings(settings_file))
    scenario = scenario_from_dict(data)
    (out / "drive.json").write_text(json.dumps({"name": "drive", "duration_s": 30.0, "drive": drive_table}))
    report = out / "plant.json"
    with start_broker(out / "bus.sock") as broker:
        drive = subprocess.Popen([sys.executable, "-m", "hil", "plant", "--channel", broker.channel, "--scenario",
                                  str(out / "drive.json"), "--watchdog-timeout-s", "0.5", "--report", str(report)])
        try:
            with open_bus(broker.channel) as bus:
                summary = deploy_run(scenario, bus, out / "run", Limits(), lambda: False, frame_max_age_s=0.5,
                                     start_timeout_s=60.0, settings_file=settings_file)  # the drive starts slowly
        finally:
            drive.terminate()
            drive.wait(30)
    return summary, read_step_log(step_log_path(report))


@pytest.fixture(scope="session", params=["odrive", "cia402"])
def deploy_mcap(request, tmp_path_factory):
    """A 2-s deploy run of each profile (odrive with a settings file, cia402 without): (profile, MCAP path, summary,
    the plant's per-sample records)."""
    out = tmp_path_factory.mktemp(f"deploy_{request.param}")
    summary, steps = run_deploy(out, request.param, settings=request.param == "odrive")
    return request.param, out / "run" / "run.mcap", summary, steps


@pytest.fixture(scope="session")
def breach_mcap(tmp_path_factory):
    """An odrive deploy run with learning off: the frozen initial network runs the hub past the angle limit (pi rad)
    within a second: (MCAP path, summary)."""
    out = tmp_path_factory.mktemp("deploy_breach")
    summary, _ = run_deploy(out, "odrive", learning=False)
    return out / "run" / "run.mcap", summary


@pytest.fixture(scope="session")
def fault_mcap(tmp_path_factory):
    """A cia402 deploy run whose emulated drive faults (EMCY over current, statusword FAULT) at 0.5 s: (MCAP, summary)."""
    out = tmp_path_factory.mktemp("deploy_fault")
    summary, _ = run_deploy(out, "cia402", fault_at_s=0.5)
    return out / "run" / "run.mcap", summary
