"""The controller cross-compiled for Cortex-M4 / M0+ and run in unicorn (firmware_model.cortex_m.controller).

The emulated ``flexctl_step`` must reproduce the golden vectors (every torque, state and
weight CRC, every checkpoint), so the cost measurement runs the real firmware code.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

import numpy as np

from firmware_model.c_golden import (GoldenOp, GoldenStep, apply_op, checkpoint_values, golden_bytes, read_golden,
                                     steady_scenario)
from firmware_model.c_params import load_config_json
from firmware_model.config import ControllerConfig, FixedFormats
from firmware_model.fixed_controller import FixedController
from firmware_model.interface import Measurement

pytest.importorskip("unicorn", reason="unicorn not installed (pip install -e '.[test]')")
pytest.importorskip("capstone", reason="capstone not installed (pip install -e '.[test]')")
pytest.importorskip("elftools", reason="pyelftools not installed (pip install -e '.[test]')")

from firmware_model.cortex_m.image import arm_gcc_available  # noqa: E402

pytestmark = pytest.mark.skipif(
    not arm_gcc_available(),
    reason="arm-none-eabi-gcc not installed (CI: apt-get update && apt-get install -y gcc-arm-none-eabi)",
)

from firmware_model.cortex_m.controller import CortexMController, profile_golden  # noqa: E402

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"
CASES = ("default", "filtered_2gauge", "truth_4gauge")
SUPERVISOR_CASES = ("supervisor_2gauge", "supervisor_law")
"""The learning supervisor's trips and fallbacks (its weight norm has an ARMv7-M assembly path)."""


def _measurement(config: ControllerConfig, item: GoldenStep) -> Measurement:
    truth = item.tip_truth_counts if config.tip_source == "truth" else None
    return Measurement(item.encoder_counts, item.strain_adc, item.setpoint_counts, truth)


def replay(ctl, config: ControllerConfig, data: bytes, max_steps: int | None = None) -> int:
    """Every golden record and checkpoint against the emulated controller; returns steps checked."""
    _, items = read_golden(data)
    steps = 0
    for item in items:
        if isinstance(item, GoldenStep):
            if max_steps is not None and steps == max_steps:
                break
            apply_op(ctl, item.op)
            cmd = ctl.step(_measurement(config, item))
            got = (cmd.torque_q15, int(cmd.state), ctl.weight_crc32)
            assert got == (item.torque_q15, item.state, item.weight_crc32), f"step {steps}"
            steps += 1
        else:
            assert checkpoint_values(ctl) == item, f"checkpoint after step {steps}"
    return steps


@pytest.mark.parametrize("name", CASES + SUPERVISOR_CASES)
def test_m4_emulation_matches_golden(name: str, emu_root: Path) -> None:
    """Cortex-M4 -O2 build: every golden step (faults, corruption, modes, supervisor trips) bit-exact."""
    config = load_config_json(GOLDEN_DIR / f"{name}.json")
    data = (GOLDEN_DIR / f"{name}.golden").read_bytes()
    header, _ = read_golden(data)
    assert replay(CortexMController(config, "cortex-m4", build_root=emu_root), config, data) == header[2]


@pytest.mark.parametrize("name", CASES)
def test_m0plus_emulation_matches_golden(name: str, emu_root: Path) -> None:
    """Cortex-M0+ build (64-bit multiplies and the modulo through libgcc): 10,000 steps per case."""
    config = load_config_json(GOLDEN_DIR / f"{name}.json")
    data = (GOLDEN_DIR / f"{name}.golden").read_bytes()
    assert replay(CortexMController(config, "cortex-m0plus", build_root=emu_root), config, data, 10_000) == 10_000


def test_learning_profile(emu_root: Path) -> None:
    """A learning step costs more than a frozen one: the update (descend, inlined into flexctl_step) and its
    CRC work (docs/firmware-cost.md "Weight integrity": check the masters, 178 words, and store both
    registers, 267, against the frozen step's 89-word check of the forward weights); both run the step's callees."""
    config = ControllerConfig()
    learning, _ = profile_golden(config, "cortex-m4", golden_bytes(config, None, 12, 5, source=steady_scenario(True)),
                                     emu_root)
    frozen, _ = profile_golden(config, "cortex-m4", golden_bytes(config, None, 12, 5, source=steady_scenario(False)),
                                   emu_root)
    assert learning.calls == frozen.calls == 9
    assert learning.per_call()[1] > frozen.per_call()[1]
    assert "descend" not in learning.functions  # always inlined (flexctl.c FLEXCTL_HOT_INLINE)
    assert "descend_run" in learning.functions and "descend_run" not in frozen.functions  # the M4 update kernel
    assert learning.functions["flexctl_step"] + learning.functions["descend_run"] > 2 * frozen.functions["flexctl_step"]
    words = 2 * (8 * 10 + 8 + 1) + (3 * (8 * 10 + 8 + 1))  # check the masters, then store both parts (H = 8)
    assert learning.functions["flexctl_hal_crc32"] / frozen.functions["flexctl_hal_crc32"] == pytest.approx(words / 89, rel=0.03)
    assert {"flexctl_step", "flexctl_sin_phase_q15"} <= set(frozen.functions)  # tanh is inlined (tables.h)
    assert max(learning.per_call_cycles) - min(learning.per_call_cycles) < 0.05 * learning.per_call()[1]
    print(learning.report())


def _wide_setpoint(config: ControllerConfig, steps: int, seed: int):
    """``steady_scenario(True)`` with the setpoint spread over +-30,000 counts: large tip errors, large updates."""
    rng = np.random.default_rng(seed)
    ops = [GoldenOp.ARM, GoldenOp.ENABLE, GoldenOp.LEARNING_ON]
    for _ in range(steps):
        m = Measurement(int(rng.integers(-40, 40)), (int(rng.integers(-500, 500)),), int(rng.integers(-30_000, 30_000)))
        yield (int(ops.pop(0)) if ops else GoldenOp.NONE), m


@pytest.mark.parametrize(("master_frac_bits", "learning_rate", "path"), [(50, 1.0, "large step"), (40, 100.0, "near the limit")])
def test_m4_weight_update_paths(master_frac_bits: int, learning_rate: float, path: str, emu_root: Path,
                                monkeypatch: pytest.MonkeyPatch) -> None:
    """The M4 update kernel (flexctl.c descend_run) hands two cases to the C reference (descend_one), both against the
    Python model here: an update step |step| >= 2^46 (its split would not fit int32; W = 28, M = 50) and masters
    within 2^32 of the clamp limit (W = 28: +-8, M = 40, learning rate 100: masters clamped on most steps)."""
    config = ControllerConfig(learning_rate=learning_rate, supervisor_enabled=False, init_weight_scale=4.0,
                              formats=FixedFormats(weight_frac_bits=28, master_frac_bits=master_frac_bits))
    seen = {"large step": 0, "near the limit": 0}
    descend = FixedController._descend

    def counting(self, master, forward, start, step_qm, inputs):
        descend(self, master, forward, start, step_qm, inputs)
        quick = ((self.params.master_limit_qm >> 32) - 1) << 32
        seen["large step"] += abs(step_qm) >= 2**46
        seen["near the limit"] += abs(step_qm) < 2**46 and any(abs(m) >= quick for m in master[start:start + len(inputs) + 1])

    monkeypatch.setattr(FixedController, "_descend", counting)
    data = golden_bytes(config, None, 60, 5, source=_wide_setpoint)
    assert seen[path] > 50, seen
    profile, _ = profile_golden(config, "cortex-m4", data, emu_root)  # raises on any step that differs
    assert profile.calls == 57


def test_m4_reference_build_agrees_with_the_kernels(emu_root: Path) -> None:
    """-DFLEXCTL_REFERENCE (the C reference paths only: no descend_run, the C rounding shift) and the default M4 build
    both reproduce the same learning golden step by step (CMSIS-DSP style: the optimised and the plain path agree),
    and the kernels are what make the default build cheaper."""
    config = ControllerConfig()
    data = golden_bytes(config, None, 40, 5, source=steady_scenario(True))
    fast, _ = profile_golden(config, "cortex-m4", data, emu_root)
    reference, _ = profile_golden(config, "cortex-m4", data, emu_root, extra_cflags=["-DFLEXCTL_REFERENCE"])
    assert "descend_run" in fast.functions and "descend_run" not in reference.functions
    assert fast.per_call()[1] < reference.per_call()[1] - 500


def test_m4_rshift_round_var_matches_fixed_py(emu_root: Path) -> None:
    """fixed.h flexctl_rshift_round_var (the ARMv7E-M assembly for shifts 1..32, the C for the rest) equals fixed.py
    rshift_round for every shift 0..62 on int64 extremes, small values and random ones (called in the M4 image)."""
    import random

    from firmware_model.fixed import rshift_round

    machine = CortexMController(ControllerConfig(), "cortex-m4", build_root=emu_root).machine
    rng = random.Random(7)
    values = [0, 1, -1, 2**62, -(2**62), 2**63 - 1, -(2**63), 12345, -12345, *(rng.randrange(-(2**63), 2**63) for _ in range(8))]
    r1 = machine._uc_mod.arm_const.UC_ARM_REG_R1
    for shift in range(63):
        for x in values:
            machine.call("flexctl_rshift_round_var", x & 0xFFFFFFFF, (x >> 32) & 0xFFFFFFFF, shift)
            got = machine.r0() | machine.uc.reg_read(r1) << 32
            assert got - (1 << 64 if got >> 63 else 0) == rshift_round(x, shift), (x, shift)


def test_bench_reports_the_emulated_keys(emu_root: Path) -> None:
    """benchmarks/bench_c_step.py --json: the emulated figures it prints (tiny runs here)."""
    bench = _bench()
    config = ControllerConfig()
    golden = {label: golden_bytes(config, None, 8, 5, source=steady_scenario(learning))
              for label, learning in (("learning", True), ("frozen", False))}
    out = bench.emulated(config, golden, emu_root)
    for key in ("m4_instructions_learning", "m4_cycles_learning", "m4_cycles_frozen", "m0plus_cycles_learning",
                "m0plus_cycles_frozen", "m4_hwcrc_cycles_learning", "m4_cycles_learning_p1", "m4_cycles_learning_p3"):
        assert out[key] > 0, key
    assert out["m4_cycles_learning_p1"] < out["m4_cycles_learning"] < out["m4_cycles_learning_p3"]
    assert out["m4_hwcrc_cycles_learning"] < out["m4_cycles_learning"] < out["m0plus_cycles_learning"]
    assert out["m4_cycles_frozen"] < out["m4_cycles_learning"]


def _bench():
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_c_step.py"
    spec = importlib.util.spec_from_file_location("bench_c_step", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


