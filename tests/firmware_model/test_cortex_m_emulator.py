"""The controller cross-compiled for Cortex-M4 / M0+ and run in unicorn (firmware_model.cortex_m_emulator).

The emulated ``flexctl_step`` must reproduce the golden vectors (every torque, state and
weight CRC, every checkpoint), so the cost measurement runs the real firmware code; the
profile counts every executed instruction (the block hook agrees with a per-instruction hook).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_model.c_golden import (GoldenStep, apply_op, checkpoint_values, golden_bytes, read_golden,
                                     steady_scenario)
from firmware_model.c_params import load_config_json
from firmware_model.config import ControllerConfig
from firmware_model.interface import Measurement

pytest.importorskip("unicorn", reason="unicorn not installed (pip install -e '.[test]')")
pytest.importorskip("capstone", reason="capstone not installed (pip install -e '.[test]')")
pytest.importorskip("elftools", reason="pyelftools not installed (pip install -e '.[test]')")

from firmware_model import cortex_m_emulator as emu  # noqa: E402

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"
CASES = ("default", "filtered_2gauge", "truth_4gauge")

pytestmark = pytest.mark.skipif(
    not emu.arm_gcc_available(),
    reason="arm-none-eabi-gcc not installed (CI: apt-get update && apt-get install -y gcc-arm-none-eabi)",
)


@pytest.fixture(scope="session")
def emu_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("emu-build")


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


@pytest.mark.parametrize("name", CASES)
def test_m4_emulation_matches_golden(name: str, emu_root: Path) -> None:
    """Cortex-M4 -O2 build: all 100,000 golden steps (faults, corruption, modes) bit-exact."""
    config = load_config_json(GOLDEN_DIR / f"{name}.json")
    data = (GOLDEN_DIR / f"{name}.golden").read_bytes()
    header, _ = read_golden(data)
    assert replay(emu.CortexMController(config, "cortex-m4", build_root=emu_root), config, data) == header[2]


@pytest.mark.parametrize("name", CASES)
def test_m0plus_emulation_matches_golden(name: str, emu_root: Path) -> None:
    """Cortex-M0+ build (64-bit multiplies and the modulo through libgcc): 10,000 steps per case."""
    config = load_config_json(GOLDEN_DIR / f"{name}.json")
    data = (GOLDEN_DIR / f"{name}.golden").read_bytes()
    assert replay(emu.CortexMController(config, "cortex-m0plus", build_root=emu_root), config, data, 10_000) == 10_000


@pytest.mark.parametrize("cpu", emu.CPUS)
def test_block_profile_counts_every_instruction(cpu: str, emu_root: Path) -> None:
    """The block-hook count agrees with a per-instruction code hook on every unconditional
    instruction. (Unicorn calls the code hook at the IT and only for the IT-block instructions
    whose condition passes; the profile counts the IT and every instruction of its block, as
    the core issues them: a failed one still takes its cycle.)"""
    from collections import Counter

    import unicorn

    config = ControllerConfig()
    data = golden_bytes(config, None, 8, 5, source=steady_scenario(True))
    ctl = emu.CortexMController(config, cpu, build_root=emu_root)
    _, items = read_golden(data)
    steps = [i for i in items if isinstance(i, GoldenStep)]
    for item in steps[:6]:
        apply_op(ctl, item.op)
        ctl.step(_measurement(config, item))
    hooked: Counter = Counter()
    hook = ctl._uc.hook_add(unicorn.UC_HOOK_CODE, lambda uc, addr, size, _: hooked.update((addr,)))
    profile = ctl.start_profile()
    apply_op(ctl, steps[6].op)
    cmd = ctl.step(_measurement(config, steps[6]))
    ctl.stop_profile()
    ctl._uc.hook_del(hook)
    assert (cmd.torque_q15, ctl.weight_crc32) == (steps[6].torque_q15, steps[6].weight_crc32)
    assert profile.calls == 1
    executed = ctl.executed()
    assert sum(executed.values()) == profile.instructions
    plain = [a for a in executed if ctl.instruction(a).cls != "IT" and not ctl.instruction(a).conditional]
    assert len(plain) > 100
    assert all(executed[a] == hooked[a] for a in plain)
    assert sum(executed[a] for a in plain) > 0.7 * profile.instructions  # most of the step is unconditional code
    assert sum(profile.functions.values()) == profile.instructions
    assert sum(profile.class_cycles.values()) == profile.cycles
    assert profile.cycles > profile.instructions  # loads, branches, returns cost more than 1


def test_learning_profile(emu_root: Path) -> None:
    """A learning step costs more than a frozen one: the update (descend, inlined into flexctl_step) and the
    second CRC pass (the new image's); both run the step's callees."""
    config = ControllerConfig()
    learning, _ = emu.profile_golden(config, "cortex-m4", golden_bytes(config, None, 12, 5, source=steady_scenario(True)),
                                     emu_root)
    frozen, _ = emu.profile_golden(config, "cortex-m4", golden_bytes(config, None, 12, 5, source=steady_scenario(False)),
                                   emu_root)
    assert learning.calls == frozen.calls == 9
    assert learning.per_call()[1] > frozen.per_call()[1]
    assert "descend" not in learning.functions  # always inlined (flexctl.c FLEXCTL_HOT_INLINE)
    assert learning.functions["flexctl_step"] > 2 * frozen.functions["flexctl_step"]
    assert learning.functions["flexctl_hal_crc32"] == 2 * frozen.functions["flexctl_hal_crc32"]  # verify + new image
    assert {"flexctl_step", "tanh_q15"} <= set(frozen.functions)
    assert max(learning.per_call_cycles) - min(learning.per_call_cycles) < 0.05 * learning.per_call()[1]
    print(learning.report())


def test_timing_tables() -> None:
    m4 = emu.timing_table("cortex-m4")
    m0 = emu.timing_table("cortex-m0plus")
    assert "SMULL" in m4 and "1+N" in m4 and "P=2" in m4
    assert "__aeabi_lmul" in m0 and "3+N" in m0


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
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_c_step.py"
    spec = importlib.util.spec_from_file_location("bench_c_step", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_secoc_in_the_emulator_equals_python_and_is_costed(emu_root: Path) -> None:
    """flexlink_secoc_verify / _mac on M4 and M0+, T-table and reference AES: every MAC equals hil.can.secoc's
    (profile_secoc raises otherwise), a flipped MAC bit is refused, the T-table path is the faster one."""
    out = _bench().emulated_secoc(ControllerConfig(), emu_root, calls=4)
    for cpu in ("m4", "m0plus"):
        assert 0 < out[f"{cpu}_cycles_secoc_verify"] < out[f"{cpu}_cycles_secoc_verify_reference"]
        assert out[f"{cpu}_profile_secoc_verify"].calls == 4
        assert "encrypt_columns" in out[f"{cpu}_profile_secoc_verify"].functions  # the AES rounds
    assert out["m4_cycles_secoc_verify"] < out["m0plus_cycles_secoc_verify"]
    assert out["m4_cycles_secoc_mac_mode_command"] > 0


def test_secoc_verify_refuses_a_wrong_mac_in_the_emulator(emu_root: Path) -> None:
    raw, sensor, _ = _bench().secoc_vectors(2)
    ctl = emu.CortexMController(ControllerConfig(), "cortex-m4", build_root=emu_root)
    ctl.secoc_init(raw)
    v = sensor[0]
    assert not ctl.secoc_verify(v.data_id, v.frames, v.fv, v.mac ^ 0x8000_0000)
    assert ctl.secoc_verify(v.data_id, v.frames, v.fv, v.mac)
    assert not ctl.secoc_verify(v.data_id, v.frames, v.fv, v.mac)  # replayed: the FV is not above the last
    assert ctl.secoc_mac(v.data_id, v.frames, v.fv) == v.mac
