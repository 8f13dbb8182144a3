"""Sweep engine: rows equal the batched loop's verdicts, batch size and Dask workers change nothing."""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest

from hil.studies.simulate import simulate
from hil.studies.sweep import RESULTS_FILE, SCHEMA, batches, jobs_of, run_sweep
from hil.studies.sweep_grid import OPTIONS, SweepSpec

SPEC = SweepSpec({"length_m": (0.4, 0.8), "q": (0.5, 1.0), "seed": (0, 1)},
                 OPTIONS | {"duration_s": 6.0, "reference": "square:0.5:4", "realistic_sensors": True})


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    out = tmp_path_factory.mktemp("single")
    summary = run_sweep(jobs_of(SPEC), out, workers=0, batch_size=8, keep_best=2)
    return summary, pq.read_table(out / RESULTS_FILE)


def test_one_row_per_point_with_settings_and_verdict(single):
    summary, table = single
    assert table.num_rows == summary.configurations == 8 and table.schema == SCHEMA
    assert table.column("index").to_pylist() == list(range(8))
    rows = table.to_pylist()
    assert {r["length_m"] for r in rows} == {0.4, 0.8} and {r["seed"] for r in rows} == {0, 1}
    assert all(0.9 < r["fixed_point_radius"] < 1.1 for r in rows)


def test_a_row_equals_the_one_run_loop(single):
    _, table = single
    job = jobs_of(SPEC)[5]
    expected = simulate(job.settings).metrics
    row = table.to_pylist()[5]
    assert row["verdict"] == expected.verdict and row["horizon"] == expected.horizon
    assert row["rms_error_rad"] == expected.rms_error_rad and row["overshoot_pct"] == expected.overshoot_pct


def test_batch_size_does_not_change_the_rows(single, tmp_path):
    _, table = single
    run_sweep(jobs_of(SPEC), tmp_path, workers=0, batch_size=3)
    assert pq.read_table(tmp_path / RESULTS_FILE).equals(table)


def test_a_two_worker_local_cluster_gives_the_single_process_rows(single, tmp_path):
    _, table = single
    summary = run_sweep(jobs_of(SPEC), tmp_path, workers=2, batch_size=3)
    assert summary.workers == 2 and summary.batches == 3
    assert pq.read_table(tmp_path / RESULTS_FILE).equals(table)


def test_batches_share_reference_and_shape():
    jobs = jobs_of(SweepSpec({"length_m": (0.4, 1.6), "gauges": (1, 2)}, OPTIONS | {"duration_s": 1.0}))
    pieces = batches(jobs, 10)
    assert len(pieces) == 4
    for piece in pieces:
        assert len({(j.settings.reference, len(j.settings.plant.gauge_xi)) for j in piece}) == 1
    with pytest.raises(ValueError, match="batch_size"):
        batches(jobs, 0)


def test_a_bad_point_is_named_before_anything_runs():
    with pytest.raises(ValueError, match="sweep point .*learning_rate"):
        jobs_of(SweepSpec({"learning_rate": (0.1, 500.0)}, OPTIONS | {"duration_s": 1.0}))
