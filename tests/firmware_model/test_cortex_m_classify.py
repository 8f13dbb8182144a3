"""Instruction classes and cycles (firmware_model.cortex_m.classify) on hand-assembled Thumb code."""

from __future__ import annotations

import pytest

capstone = pytest.importorskip("capstone", reason="capstone not installed (pip install -e '.[test]')")

import capstone.arm as cs_arm  # noqa: E402

from firmware_model.cortex_m.classify import address_stall, classify, pipelines  # noqa: E402
from firmware_model.cortex_m.timing import M0PLUS_TIMING, M4_TIMING  # noqa: E402


def _insns(code: bytes) -> list:
    cs = capstone.Cs(capstone.CS_ARCH_ARM, capstone.CS_MODE_THUMB | capstone.CS_MODE_MCLASS)
    cs.detail = True
    return list(cs.disasm(code, 0x0800_0000))


def test_classes_and_cycles() -> None:
    # ldr r0, [r1]; ldr r2, [r3]; bx lr; muls r0, r1, r0; str r0, [r1]; pop {r4, pc}
    ldr1, ldr2, bx, muls, store, pop = _insns(bytes.fromhex("0868 1a68 7047 4843 0860 10bd"))
    assert classify(ldr1, M4_TIMING, cs_arm) == ("load", 2, 0)
    assert classify(bx, M4_TIMING, cs_arm) == ("call/return", 1, 3)
    assert classify(bx, M0PLUS_TIMING, cs_arm) == ("call/return", 1, 2)
    assert classify(muls, M4_TIMING, cs_arm) == ("mul", 1, 0)
    assert classify(store, M0PLUS_TIMING, cs_arm) == ("store", 2, 0)
    assert classify(pop, M4_TIMING, cs_arm) == ("return", 1, 1 + 2 + 2)


def test_m4_load_pipelining_and_address_stall() -> None:
    # ldr r0, [r1]; ldr r2, [r3]; ldr r2, [r0]; adds r1, #4; ldr r0, [r1]
    ldr1, ldr2, ldr_dep, adds, ldr_after_add = _insns(bytes.fromhex("0868 1a68 0268 0431 0868"))
    assert pipelines(ldr1, ldr2, "cortex-m4", cs_arm)
    assert not pipelines(ldr1, ldr_dep, "cortex-m4", cs_arm)  # addressed by the first load's result
    assert not pipelines(ldr1, ldr2, "cortex-m0plus", cs_arm)
    assert address_stall(adds, ldr_after_add, "cortex-m4", M4_TIMING, cs_arm)
    assert not address_stall(adds, ldr_after_add, "cortex-m0plus", M0PLUS_TIMING, cs_arm)
