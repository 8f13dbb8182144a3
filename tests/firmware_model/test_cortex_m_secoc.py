"""SecOC in the emulator (firmware_model.cortex_m.secoc): the MAC equals Python's, verify refuses what it must."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from firmware_model.config import ControllerConfig

pytest.importorskip("unicorn", reason="unicorn not installed (pip install -e '.[test]')")
pytest.importorskip("capstone", reason="capstone not installed (pip install -e '.[test]')")
pytest.importorskip("elftools", reason="pyelftools not installed (pip install -e '.[test]')")

from firmware_model.cortex_m.image import arm_gcc_available  # noqa: E402

pytestmark = pytest.mark.skipif(
    not arm_gcc_available(),
    reason="arm-none-eabi-gcc not installed (CI: apt-get update && apt-get install -y gcc-arm-none-eabi)",
)

from firmware_model.cortex_m.controller import CortexMController  # noqa: E402
from firmware_model.cortex_m.secoc import EmulatedSecoc  # noqa: E402


def _bench():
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
        functions = out[f"{cpu}_profile_secoc_verify"].functions  # the AES rounds (M4: the assembly path)
        assert ("encrypt_columns_dsp" if cpu == "m4" else "encrypt_columns") in functions
    assert out["m4_cycles_secoc_verify"] < out["m0plus_cycles_secoc_verify"]
    assert out["m4_cycles_secoc_mac_mode_command"] > 0


def test_secoc_verify_refuses_a_wrong_mac_in_the_emulator(emu_root: Path) -> None:
    raw, sensor, _ = _bench().secoc_vectors(2)
    secoc = EmulatedSecoc(CortexMController(ControllerConfig(), "cortex-m4", build_root=emu_root).machine)
    secoc.init(raw)
    v = sensor[0]
    assert not secoc.verify(v.data_id, v.frames, v.fv, v.mac ^ 0x8000_0000)
    assert secoc.verify(v.data_id, v.frames, v.fv, v.mac)
    assert not secoc.verify(v.data_id, v.frames, v.fv, v.mac)  # replayed: the FV is not above the last
    assert secoc.mac(v.data_id, v.frames, v.fv) == v.mac


def test_m4_assembly_aes_agrees_with_the_c_t_table_path(emu_root: Path) -> None:
    """CMSIS-DSP style: the M4's scheduled assembly rounds (default) and the C T-table path (-DFLEXLINK_SECOC_AES_C)
    both give Python's MAC on every vector (profile_secoc raises otherwise), and the assembly is the cheaper one."""
    from firmware_model.cortex_m import profile_secoc

    raw, sensor, mode = _bench().secoc_vectors(6)
    builds = {}
    for name, flags in (("asm", ()), ("c", ("-DFLEXLINK_SECOC_AES_C",))):
        verify, _, _ = profile_secoc(ControllerConfig(), "cortex-m4", raw, sensor, emu_root, flags)  # 26 B: 2 blocks
        _, mac, _ = profile_secoc(ControllerConfig(), "cortex-m4", raw, mode, emu_root, flags)  # 18 B: padded
        builds[name] = (verify, mac)
    assert "encrypt_columns_dsp" in builds["asm"][0].functions and "encrypt_columns_dsp" not in builds["c"][0].functions
    assert builds["asm"][0].per_call()[1] < builds["c"][0].per_call()[1] - 200  # two blocks, >= 100 cycles a block less
    assert builds["asm"][1].per_call()[1] < builds["c"][1].per_call()[1] - 200
