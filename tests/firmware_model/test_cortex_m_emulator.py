"""The emulator's block profiler (firmware_model.cortex_m.emulator): every executed instruction counted.

The block hook's count agrees with a per-instruction hook; the profile's functions and classes
add up to its instructions and cycles.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from firmware_model.c_golden import GoldenStep, apply_op, golden_bytes, read_golden, steady_scenario
from firmware_model.config import ControllerConfig
from firmware_model.interface import Measurement

pytest.importorskip("unicorn", reason="unicorn not installed (pip install -e '.[test]')")
pytest.importorskip("capstone", reason="capstone not installed (pip install -e '.[test]')")
pytest.importorskip("elftools", reason="pyelftools not installed (pip install -e '.[test]')")

from firmware_model.cortex_m.image import arm_gcc_available  # noqa: E402

pytestmark = pytest.mark.skipif(
    not arm_gcc_available(),
    reason="arm-none-eabi-gcc not installed (CI: apt-get update && apt-get install -y gcc-arm-none-eabi)",
)

from firmware_model.cortex_m.controller import CortexMController  # noqa: E402
from firmware_model.cortex_m.image import CPUS  # noqa: E402


def _measurement(config: ControllerConfig, item: GoldenStep) -> Measurement:
    return Measurement(item.encoder_counts, item.strain_adc, item.setpoint_counts)


@pytest.mark.parametrize("cpu", CPUS)
def test_block_profile_counts_every_instruction(cpu: str, emu_root: Path) -> None:
    """The block-hook count agrees with a per-instruction code hook on every unconditional
    instruction. (Unicorn calls the code hook at the IT and only for the IT-block instructions
    whose condition passes; the profile counts the IT and every instruction of its block, as
    the core issues them: a failed one still takes its cycle.)"""
    import unicorn

    config = ControllerConfig()
    data = golden_bytes(config, None, 8, 5, source=steady_scenario(True))
    ctl = CortexMController(config, cpu, build_root=emu_root)
    _, items = read_golden(data)
    steps = [i for i in items if isinstance(i, GoldenStep)]
    for item in steps[:6]:
        apply_op(ctl, item.op)
        ctl.step(_measurement(config, item))
    hooked: Counter = Counter()
    hook = ctl.machine.uc.hook_add(unicorn.UC_HOOK_CODE, lambda uc, addr, size, _: hooked.update((addr,)))
    profile = ctl.start_profile()
    apply_op(ctl, steps[6].op)
    cmd = ctl.step(_measurement(config, steps[6]))
    ctl.stop_profile()
    ctl.machine.uc.hook_del(hook)
    assert (cmd.torque_q15, ctl.weight_crc32) == (steps[6].torque_q15, steps[6].weight_crc32)
    assert profile.calls == 1
    executed = ctl.machine.executed()
    assert sum(executed.values()) == profile.instructions
    plain = [a for a in executed if ctl.machine.instruction(a).cls != "IT" and not ctl.machine.instruction(a).conditional]
    assert len(plain) > 100
    assert all(executed[a] == hooked[a] for a in plain)
    assert sum(executed[a] for a in plain) > 0.7 * profile.instructions  # most of the step is unconditional code
    assert sum(profile.functions.values()) == profile.instructions
    assert sum(profile.class_cycles.values()) == profile.cycles
    assert profile.cycles > profile.instructions  # loads, branches, returns cost more than 1


