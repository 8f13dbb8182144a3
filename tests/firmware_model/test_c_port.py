"""The C firmware against the Python model: golden vectors, ctypes, sanitizers, Cortex-M builds.

Golden vectors (``tests/golden/``, 150,000 steps over five configurations, with online
learning, saturation, sensor timeouts, weight corruption, mode changes and random inputs)
were written by ``FixedController``; the C must reproduce every torque, state, weight CRC,
counter, telemetry integer and master weight. A prefix is regenerated here to prove the
stored files are what the model produces today; hypothesis drives the two side by side on
fresh random inputs.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_model.c_controller import CController
from firmware_model.c_arm import arm_report
from firmware_model.c_bundle import build_host, export_bundle
from firmware_model.c_golden import GOLDEN_HEADER, GoldenOp, GoldenStep, apply_op, checkpoint_values, golden_bytes, read_golden
from firmware_model.c_params import load_config_json, params_crc32
from firmware_model.config import ControllerConfig
from firmware_model.fixed_controller import FixedController
from firmware_model.interface import Measurement
from firmware_model.weights import Weights, initial_weights
from hil.can.protocol import DBC_PATH

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"
_spec = importlib.util.spec_from_file_location("make_golden", GOLDEN_DIR / "make_golden.py")
make_golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_golden)
CASES = sorted(make_golden.CASES)
SANITIZE = "-fsanitize=undefined,address -fno-sanitize-recover=all -fno-omit-frame-pointer"
ARM_GCC = shutil.which("arm-none-eabi-gcc")


def golden_config(name: str) -> ControllerConfig:
    return load_config_json(GOLDEN_DIR / f"{name}.json")


@pytest.fixture(scope="session")
def build_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("c-build")


def test_golden_cases_total_at_least_150k_steps() -> None:
    steps = [GOLDEN_HEADER.unpack_from((GOLDEN_DIR / f"{n}.golden").read_bytes())[2] for n in CASES]
    assert sum(steps) >= 150_000
    for name in CASES:
        assert golden_config(name) == make_golden.CASES[name][0]


@pytest.mark.parametrize("name", CASES)
def test_golden_prefix_regenerates(name: str) -> None:
    """The stored file starts with what the Python model produces now (first 1000 steps)."""
    config, _, seed, source = make_golden.CASES[name]
    stored = (GOLDEN_DIR / f"{name}.golden").read_bytes()
    fresh = golden_bytes(config, None, 1000, seed, source=source)
    h = GOLDEN_HEADER.size
    assert fresh[:8] == stored[:8] and fresh[12:h] == stored[12:h]  # all but the step count
    assert fresh[h:] == stored[h : len(fresh)]


@pytest.mark.parametrize("name", CASES)
def test_golden_runner_strict_build(name: str, build_root: Path) -> None:
    """-std=c99 -Wall -Wextra -Werror -pedantic -O2 build; the C runner replays every step."""
    out = build_host(golden_config(name), build_root)
    result = subprocess.run([str(out / "build" / "golden_runner"), str(GOLDEN_DIR / f"{name}.golden")], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith(" 0 mismatches")


@pytest.mark.parametrize("name", CASES)
def test_golden_runner_sanitized(name: str, build_root: Path) -> None:
    """The same replay under AddressSanitizer and UndefinedBehaviorSanitizer (aborts on any finding)."""
    out = build_host(golden_config(name), build_root, SANITIZE)
    result = subprocess.run([str(out / "build" / "golden_runner"), str(GOLDEN_DIR / f"{name}.golden")], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "runtime error" not in result.stderr


def replay(controller, config: ControllerConfig, data: bytes, max_steps: int | None = None) -> int:
    """Drive ``controller`` through a golden file, asserting every value; returns steps checked."""
    header, items = read_golden(data)
    steps = 0
    for item in items:
        if isinstance(item, GoldenStep):
            if max_steps is not None and steps == max_steps:
                break
            apply_op(controller, item.op)
            m = Measurement(item.encoder_counts, item.strain_adc, item.setpoint_counts,
                            item.tip_truth_counts if config.tip_source == "truth" else None)
            cmd = controller.step(m)
            got = (cmd.torque_q15, int(cmd.state), controller.weight_crc32)
            assert got == (item.torque_q15, item.state, item.weight_crc32), f"step {steps}"
            steps += 1
        else:
            assert checkpoint_values(controller) == item, f"checkpoint after step {steps}"
    return steps


@pytest.mark.parametrize("name", CASES)
def test_ctypes_controller_matches_golden(name: str, build_root: Path) -> None:
    config = golden_config(name)
    lib = build_host(config, build_root) / "build" / "libflexctl.so"
    data = (GOLDEN_DIR / f"{name}.golden").read_bytes()
    assert replay(CController(config, library_path=lib), config, data) == make_golden.CASES[name][1]


def test_ctypes_sanitized_library(build_root: Path) -> None:
    """The ASan/UBSan shared library driven through ctypes (in a child with the ASan runtime preloaded)."""
    name = "filtered_2gauge"
    config = golden_config(name)
    lib = build_host(config, build_root, SANITIZE) / "build" / "libflexctl.so"
    asan = subprocess.run(["gcc", "-print-file-name=libasan.so"], capture_output=True, text=True).stdout.strip()
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_c_port import replay, golden_config, GOLDEN_DIR
        from firmware_model.c_controller import CController
        config = golden_config({name!r})
        data = (GOLDEN_DIR / {name + '.golden'!r}).read_bytes()
        print("steps", replay(CController(config, library_path={str(lib)!r}), config, data, 8000))
        """
    )
    env = dict(os.environ, LD_PRELOAD=asan, ASAN_OPTIONS="detect_leaks=0")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "steps 8000" in result.stdout


# -- side by side on fresh inputs ------------------------------------------------------------
_CONFIG = ControllerConfig(tip_gain_rad_per_count=(-2e-5, 1e-5), strain_offset_counts=(10, -5), learning_rate=0.02,
                           tip_blend=0.7, strain_rate_weight=0.4, c3b=-0.5, envelope_strain_counts=30000)
_I32 = st.integers(-(2**31), 2**31 - 1)
_I16 = st.integers(-(2**15), 2**15 - 1)
_SMALL = st.integers(-5000, 5000)
_measurement = st.tuples(st.one_of(_SMALL, _I32), st.one_of(_SMALL, _I32), st.tuples(st.one_of(st.integers(-300, 300), _I16), _I16))
_op = st.sampled_from([int(op) for op in GoldenOp if op != GoldenOp.RESTORE_WEIGHTS] + [int(GoldenOp.NONE)] * 12)


@pytest.fixture(scope="module")
def side_by_side_library(tmp_path_factory) -> Path:
    return build_host(_CONFIG, tmp_path_factory.mktemp("c-side")) / "build" / "libflexctl.so"


class _Python:
    """FixedController with the corruption hook of the golden ops."""

    def __init__(self, config: ControllerConfig) -> None:
        self.model = FixedController(config)

    def __getattr__(self, name: str):
        return getattr(self.model, name)

    def corrupt_weight(self) -> None:
        self.model.m_hidden_qm[0] ^= 1

    def corrupt_snapshot(self) -> None:
        self.model.supervisor.snapshot_hidden_qm[0] ^= 1


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(_op, _measurement), min_size=1, max_size=150))
def test_hypothesis_side_by_side(side_by_side_library: Path, sequence) -> None:
    """Random op/measurement sequences: every command and the whole telemetry dict identical."""
    c = CController(_CONFIG, library_path=side_by_side_library)
    py = _Python(_CONFIG)
    c.enable()
    py.enable()
    for op, (enc, setpoint, adc) in sequence:
        apply_op(c, op)
        apply_op(py, op)
        m = Measurement(enc, adc, setpoint)
        assert c.step(m) == py.step(m)
        assert c.telemetry() == py.telemetry()
    assert c.master_weights() == (py.m_hidden_qm, py.m_output_qm)


def test_trained_weights_set_and_read_back(side_by_side_library: Path) -> None:
    trained = initial_weights(_CONFIG)
    trained = Weights(trained.hidden * 7.0 - 0.3, trained.output * 11.0 + 0.2)
    c = CController(_CONFIG, trained, library_path=side_by_side_library)
    py = FixedController(_CONFIG, trained)
    assert c.master_weights() == (py.m_hidden_qm, py.m_output_qm)
    assert c.weight_crc32 == py.weight_crc32
    assert (c.weights.hidden == py.weights.hidden).all() and (c.weights.output == py.weights.output).all()
    c.set_weights(initial_weights(_CONFIG))
    assert c.weight_crc32 == FixedController(_CONFIG).weight_crc32
    c.restore_initial_weights()
    assert c.weight_crc32 == py.weight_crc32


def test_invalid_inputs_raise_like_the_model(side_by_side_library: Path) -> None:
    c = CController(_CONFIG, library_path=side_by_side_library)
    py = FixedController(_CONFIG)
    for bad in (Measurement(2**31, (0, 0), 0), Measurement(0, (0,), 0), Measurement(0, (0, 40000), 0)):
        with pytest.raises(ValueError) as c_err:
            c.step(bad)
        with pytest.raises(ValueError) as py_err:
            py.step(bad)
        assert str(c_err.value) == str(py_err.value)


def test_library_for_another_config_is_refused(side_by_side_library: Path) -> None:
    with pytest.raises(ValueError, match="another configuration"):
        CController(dataclasses.replace(_CONFIG, weight_seed=9), library_path=side_by_side_library)


@pytest.mark.parametrize("change", [{"q": 5.0}, {"velocity_observer_hz": 12.0}, {"envelope_hub_velocity_rad_s": 40.0}])
def test_library_with_the_same_weights_but_other_constants_is_refused(side_by_side_library: Path, change) -> None:
    """Issue 11: the initial weights (and their CRC) do not depend on q, so the weight check alone
    let a library built for q = 1 drive a q = 5 controller (torques differed in 199 of 200 steps).
    The library's compiled-in CRC-32 of its parameters is compared with the config's."""
    other = dataclasses.replace(_CONFIG, **change)
    assert FixedController(other).weight_crc32 == FixedController(_CONFIG).weight_crc32
    assert params_crc32(other) != params_crc32(_CONFIG)
    with pytest.raises(ValueError, match=r"parameters CRC-32 is 0x[0-9A-F]{8}, this config's is 0x[0-9A-F]{8}"):
        CController(other, library_path=side_by_side_library)
    assert CController(_CONFIG, library_path=side_by_side_library).step(Measurement(0, (0, 0), 0)).state == 0


def test_ten_to_the_six_nyquist_steps_in_a_sanitizer_build(build_root: Path) -> None:
    """Issue 11: an encoder alternating between the int32 extremes (strain between the int16 ones) in
    RUN with learning, 10**6 steps under ASan/UBSan (it overflowed after ~33,555 steps before the
    Tustin state was saturated). The run ends in RUN with the state at its +-2**60 limit."""
    config = golden_config("tustin_nyquist")
    out = build_host(config, build_root, SANITIZE)
    result = subprocess.run([str(out / "build" / "golden_runner"), "--nyquist", "1000000"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "runtime error" not in result.stderr
    assert "1000000 steps, state 2, fault 0" in result.stdout
    assert "tustin_x_qv -1152921504606846976" in result.stdout  # -2**60 after an even number of steps


# -- Cortex-M ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def arm_bundle(tmp_path_factory) -> Path:
    if ARM_GCC is None:
        pytest.skip("arm-none-eabi-gcc not installed (CI: apt-get update && apt-get install -y gcc-arm-none-eabi)")
    out = tmp_path_factory.mktemp("arm-bundle")
    export_bundle(out, ControllerConfig(), None, DBC_PATH, golden_steps=0)
    return out


CORE_TEXT_LIMIT_BYTES = {"cortex-m4": 40 * 1024, "cortex-m0plus": 32 * 1024}
"""The controller core's code size bound per core [B] (M4 35,644 B and M0+ 31,852 B measured)."""


@pytest.mark.parametrize("cpu", ["cortex-m4", "cortex-m0plus"])
def test_cortex_m_build(arm_bundle: Path, cpu: str) -> None:
    """Cross-compiles warning-free; no float or allocation symbol linked; static RAM and stack bounded."""
    report = arm_report(arm_bundle, cpu)
    print(report)
    assert report.forbidden == ()
    assert not any(s.startswith(("__aeabi_f", "__aeabi_d", "__aeabi_i2f", "__aeabi_i2d")) for s in report.undefined)
    assert {"malloc", "free", "calloc", "realloc"}.isdisjoint(report.undefined)
    assert report.core_data == 0 and report.core_bss == 0  # the controller owns no RAM; flexctl_t is the caller's
    assert 0 < report.step_stack_bytes <= 512
    # the M4 build unrolls the forward pass and the update (docs/firmware-cost.md: about +9 KB for -2,200 cycles a
    # learning step); the whole image's flash goal (64 KB) is checked on the image (test_flexlink_app.py)
    assert report.core_text < CORE_TEXT_LIMIT_BYTES[cpu]
    assert set(report.stack_unknown) <= {"__aeabi_lmul", "__aeabi_idivmod"}
