"""benchmarks/bench_adaptation.py: a small configuration runs, its JSON has the keys the page is made from."""

import importlib.util
from pathlib import Path

_SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_adaptation.py"
_SPEC = importlib.util.spec_from_file_location("bench_adaptation", _SCRIPT)
bench = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(bench)

ROW_KEYS = {"name", "length_m", "scenario", "controller", "change_s", "duration_s", "verdict", "before", "after",
            "reconverge_s", "tail_rms_rad", "peak_torque_after_nm", "changes_applied", "wall_s"}


def test_a_small_bench_has_every_key_and_renders_its_page():
    result = bench.run_bench([0.4], ["gauge_gain_-15pct"], ["ann_learning_tuned", "ann_frozen", "law"], steps=4,
                             pretrain_periods=1.0, workers=1)
    assert set(result) == {"lengths_m", "scenarios", "controllers", "steps", "pretrain_periods", "workers", "summary",
                           "rows", "verdicts", "wall_s"}
    assert result["summary"]["law"] == {"runs": 1, "diverged": 0, "not_reconverged": 0}
    assert sum(result["summary"]["ann_learning_tuned_vs_law"].values()) == 1
    assert [r["controller"] for r in result["rows"]] == ["ann_learning_tuned", "ann_frozen", "law"]
    for row in result["rows"]:
        assert set(row) == ROW_KEYS and row["changes_applied"] == 1 and row["duration_s"] == 40.0
        assert set(row["before"]) == {"steps", "settled", "settling_s", "overshoot_pct"}
        assert set(row["after"]) == {"steps", "settled", "settling_s", "overshoot_pct", "converged"}
    assert {(v["learner"], v["other"]) for v in result["verdicts"]} == {("ann_learning_tuned", "ann_frozen"),
                                                                        ("ann_learning_tuned", "law")}
    assert all(v["verdict"] in ("helps", "hurts", "neutral") for v in result["verdicts"])
    page = bench.markdown(result)
    assert "## 0.4 m" in page and page.count("| gauge_gain_-15pct |") == 3
    assert "ANN learning, tuned start vs fixed-point law: helps in" in page
