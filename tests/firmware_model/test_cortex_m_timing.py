"""The timing tables of the cores (firmware_model.cortex_m.timing)."""

from __future__ import annotations

from firmware_model.cortex_m.timing import M0PLUS_TIMING, M4_TIMING, TIMINGS, timing_table


def test_timing_tables() -> None:
    m4 = timing_table("cortex-m4")
    m0 = timing_table("cortex-m0plus")
    assert "SMULL" in m4 and "1+N" in m4 and "P=2" in m4
    assert "__aeabi_lmul" in m0 and "3+N" in m0


def test_every_core_has_a_timing() -> None:
    assert TIMINGS == {"cortex-m4": M4_TIMING, "cortex-m0plus": M0PLUS_TIMING}
    assert M4_TIMING.b_taken == 1 + M4_TIMING.branch_refill
