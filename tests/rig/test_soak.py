"""The 10-minute soak (marker ``soak``, deselected by default; ``pytest -m soak``): bounded memory.

The orchestrator streams every frame to the MCAP (raw as it arrives, decoded in 1-s batches)
and keeps nothing per frame; before, it grew +21.7 MB/min (1.3 GB/h). Asserted: at least 10x
below that for the orchestrator and the broker (measured 10 min: +37 MB/h, broker flat; the
orchestrator's remaining growth is not explained yet). The nodes' growth is reported, not asserted: the plant still keeps
its per-step log for the report in RAM and the controller its step times (see the README).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_soak.py"
KEPT_FRAMES_MB_PER_H = 1300.0
"""The orchestrator's growth when it kept every frame in RAM (+21.7 MB/min measured on main)."""


def _bench():
    spec = importlib.util.spec_from_file_location("bench_soak", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.soak
def test_ten_minutes_real_time_with_flat_orchestrator_and_broker_memory(tmp_path):
    figures = _bench().soak(10.0, sample_s=10.0, out=tmp_path)
    print(figures)
    assert figures["duration_s"] == pytest.approx(600.0, abs=0.1)
    for role in [r for r in ("orchestrator", "broker") if r in figures["rss"]]:  # no broker on vcan0
        slope = figures["rss"][role]["slope_mb_per_h"]
        assert slope is not None and slope < KEPT_FRAMES_MB_PER_H / 10, (role, figures["rss"][role])
