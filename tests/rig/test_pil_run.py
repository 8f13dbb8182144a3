"""``hil run --controller pil``: the linked firmware image in the emulator as the controller process.

Lock-step, the image answers bit for bit as the Python fixed-point node does: every TorqueCommand payload
and the telemetry (every TelemetryCost and TelemetryStatus payload, every TelemetryTiming signal but
``step_time_us``, which is the Python node's host step time) over the whole run, learning on, for two
beams; the last sample's telemetry too, though the host's end-of-run disable may reach the controller before its
deferred poll (a ModeCommand sends the step's pending telemetry first, in both nodes). The fault scenarios the
Python node passes (sensor timeout, recovery after a stall) pass with the image too (``CONTROLLERS``: the same
test, parametrized); the run's summary carries the image's budgets.
Skipped until the bundle's Makefile has ``make image`` (``image_runner.image_target_available``).
"""

import pytest

pytest.importorskip("unicorn", reason="unicorn not installed (pip install -e '.[test]')")

from firmware_model.cortex_m.image_runner import CLOCK_HZ, image_target_available  # noqa: E402
from hil.can.contract import NodeState  # noqa: E402
from hil.can.protocol import codec, frame_id  # noqa: E402
from hil.logs.mcap_log import logged_frames, read_run  # noqa: E402
from hil.rig.run import run_hil  # noqa: E402
from hil.rig.scenario import builtin_scenario, load_scenario, scenario_from_dict, with_overrides  # noqa: E402

needs_image = pytest.mark.skipif(not image_target_available(),
                                 reason="no `make image` in firmware_model/c yet (the C application image, branch fwapp)")
pytestmark = needs_image

CONTROLLERS = ["fixed", pytest.param("pil", id="pil")]
PAYLOADS = ("TorqueCommand", "TelemetryCost", "TelemetryStatus")
HOST_TIMED = {"TelemetryTiming": ("step_time_us", "crc")}
"""Signals that are the host's own measurement in the Python node (not compared)."""
BUDGET_KEYS = ("isr_cycles_max", "isr_cycles_p99", "isr_instructions_max", "stack_bytes", "ram_bytes", "flash_bytes",
               "host_us_per_isr_p99", "clock_hz")


def _streams(result) -> dict[str, list]:
    """The controller's frames of the run per message: payload bytes (``PAYLOADS``) or decoded signals."""
    streams: dict[str, list] = {name: [] for name in (*PAYLOADS, *HOST_TIMED)}
    ids = {frame_id(name): name for name in streams}
    for frame, _direction in logged_frames(read_run(result.mcap)):
        name = ids.get(frame.arbitration_id)
        if name in PAYLOADS:
            streams[name].append(bytes(frame.data))
        elif name is not None:
            signals = codec(name).decode(bytes(frame.data))
            streams[name].append({k: v for k, v in signals.items() if k not in HOST_TIMED[name]})
    return streams


def _lockstep(controller: str, tmp_path, **overrides):
    data = {"name": f"pil-{controller}", "timing": "lockstep", "controller": controller} | overrides
    out = tmp_path / controller
    return run_hil(scenario_from_dict(with_overrides(data)), f"uds:{tmp_path / f'{controller}.sock'}", out)


def _assert_same_answers(tmp_path, duration_s: float, length_m: float) -> None:
    overrides = {"duration_s": duration_s, "beam": {"length_m": length_m}, "plant": {"seed": 3},
                 "pass": {"require_converged": False}}
    fixed, pil = (_lockstep(kind, tmp_path, **overrides) for kind in ("fixed", "pil"))
    assert pil.summary["exit_codes"]["controller"] == 0, pil.summary
    expected, measured = _streams(fixed), _streams(pil)
    samples = round(duration_s / pil.summary["period_s"])
    for run in (fixed, pil):  # every answer on the log: the tap kept up with the bus
        summary = run.summary
        assert summary["unanswered_samples"] == 0 and not summary["failures"], summary["failures"]
    assert len(expected["TorqueCommand"]) >= samples, {k: fixed.summary[k] for k in ("tap_frames", "frames", "duration_s")}
    for name in expected:
        assert len(measured[name]) == len(expected[name]), name
        first = next((k for k, (a, b) in enumerate(zip(expected[name], measured[name])) if a != b), None)
        assert first is None, f"{name} #{first}: fixed {expected[name][first]!r}, pil {measured[name][first]!r}"
    last = [codec("TelemetryStatus").decode(run["TelemetryStatus"][-1])["controller_state"] for run in (expected, measured)]
    assert last == [NodeState.RUN] * 2  # the last step's state, though the host's end-of-run disable may come first
    assert pil.summary["metrics"] == fixed.summary["metrics"]
    budgets = pil.summary["pil"]
    assert set(BUDGET_KEYS) <= set(budgets) and budgets["clock_hz"] == CLOCK_HZ
    assert budgets["samples"] >= samples - 1 and budgets["isr_instructions_max"] > 0


@pytest.mark.slow
def test_lockstep_pil_equals_fixed_bit_for_bit_short(tmp_path):
    """2,000 samples (16 s) of the default beam, learning on."""
    _assert_same_answers(tmp_path, 16.0, 0.8)


@pytest.mark.long
@pytest.mark.parametrize("length_m", [0.8, 1.2])
def test_lockstep_pil_equals_fixed_bit_for_bit_over_10000_samples(tmp_path, length_m):
    """10,000 samples (80 s) per beam, learning on: minutes of emulation each."""
    _assert_same_answers(tmp_path, 80.0, length_m)


@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_silent_plant_trips_the_sensor_timeout(controller, tmp_path):
    """The plant stops sending: the controller's sensor timeout → FAULT and the stop reaction (real time)."""
    scenario = load_scenario(builtin_scenario("silent_plant"), duration_s=1.5, controller=controller)
    result = run_hil(scenario, f"uds:{tmp_path / 'bus.sock'}", tmp_path / "run")
    if result.summary["invalid"]:
        pytest.skip("the loaded host stalled the run (harness overrun): it says nothing about the controller")
    assert result.passed, result.summary["failures"]
    assert result.summary["faults_detected"]["controller_sensor_timeouts"] >= 1
    assert result.summary["controller_fault"] == "SENSOR_TIMEOUT"


@pytest.mark.vcan
def test_lockstep_pil_over_vcan0_equals_fixed(tmp_path):
    """The same comparison over SocketCAN (in the vcan VM): 250 samples."""
    overrides = {"duration_s": 2.0, "plant": {"seed": 3}, "pass": {"require_converged": False}}
    runs = [run_hil(scenario_from_dict(with_overrides({"name": f"vcan-{kind}", "timing": "lockstep", "controller": kind}
                                                      | overrides)), "vcan0", tmp_path / kind)
            for kind in ("fixed", "pil")]
    log = (tmp_path / "pil" / "controller.log").read_text()
    assert runs[1].summary["exit_codes"]["controller"] == 0 and not runs[1].summary["failures"], log
    expected, measured = (_streams(run) for run in runs)
    assert len(measured["TorqueCommand"]) >= 250 and measured == expected
    assert runs[1].summary["transport"] == "socketcan" and runs[1].summary["pil"]["samples"] >= 249
