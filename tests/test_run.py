"""The orchestrator: CLI, summary, pass criteria, and a readable MCAP after SIGTERM."""

import json
import signal
import subprocess
import sys
import time

from hil.cli import main
from hil.mcap_log import read_run

SUMMARY_KEYS = {"transport", "timing", "duration_s", "metrics", "lateness_s", "roundtrip_s", "deadline_misses",
                "frames", "faults_injected", "faults_detected", "controller_state", "passed", "mcap"}


def test_cli_json_summary_and_failed_criterion_exit_code(tmp_path, capsys):
    scenario = tmp_path / "expect.toml"
    scenario.write_text('controller = "float"\nduration_s = 1.0\ntiming = "lockstep"\n[pass]\nexpect_fault = "plant_watchdog"\n')
    code = main(["hil", "run", "--scenario", str(scenario), "--channel", f"uds:{tmp_path / 'bus.sock'}",
                 "--out", str(tmp_path / "run"), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 1 and not summary["passed"]
    assert SUMMARY_KEYS <= set(summary)
    assert summary["failures"] == ["expected the plant watchdog to trip; it did not"]
    assert set(summary["frames"]) >= {"sent", "received", "dropped", "bad_crc", "stale", "foreign"}
    run = read_run(summary["mcap"])
    config = run.metadata["run_config"]
    assert json.loads(config["controller_config"])["period_s"] == 0.008 and config["timing"] == "lockstep"
    assert len(run.messages["/timing"]) == 125


def test_configuration_errors_stop_before_anything_runs(tmp_path, capsys):
    code = main(["hil", "run", "--controller", "quantum", "--out", str(tmp_path / "run")])
    assert code == 2 and "quantum" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_sigterm_of_the_orchestrator_leaves_a_readable_mcap(tmp_path):
    out = tmp_path / "run"
    process = subprocess.Popen([sys.executable, "-m", "hil", "hil", "run", "--controller", "float", "--duration-s", "30",
                                "--channel", f"uds:{tmp_path / 'bus.sock'}", "--out", str(out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not (out / "plant.log").exists():
        time.sleep(0.1)
    time.sleep(2.5)
    process.send_signal(signal.SIGTERM)
    assert process.wait(30) == 143
    run = read_run(out / "run.mcap")
    assert run.complete and len(run.messages["/can/frames"]) > 100
    assert "run_config" in run.metadata


def test_sample_unwrapper_follows_wraps_and_ignores_corrupted_counters():
    from hil.run import SampleUnwrapper

    samples = SampleUnwrapper()
    assert [samples.update(c) for c in (0, 1, 2)] == [0, 1, 2]
    assert samples.update(1189) == 2  # a bit-flipped, unprotected truth counter does not jump ahead
    assert samples.update(3) == 3
    unwrap = SampleUnwrapper()
    unwrap.update(65534)
    assert [unwrap.update(c) for c in (65535, 0, 1)] == [65535, 65536, 65537]
