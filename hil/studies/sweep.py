"""Run a sweep: points -> batches -> the batched closed loop, on Dask or in this process -> one Parquet file.

``jobs_of(spec)`` builds and checks the ``SimSettings`` of every point before anything runs.
``batches`` groups them by what a batch must share (reference, duration, modes, gauges) and cuts
groups into batches of ``batch_size``; ``run_batch`` runs one batch (``BatchedLoop``) and returns one
row per point: its settings (``sweep_grid.columns_of``), every figure of its verdict
(``metric_columns``), the learned law's fixed-point radius (``hil.studies.fixed_point.analyse_loop``:
largest |z| of the sampled closed loop at dJ/dtau = 0; above 1 the law the learning is driven to is
unstable), whether the envelope faulted it and when it was frozen.

``run_sweep`` sends batches to a Dask distributed cluster — a ``LocalCluster`` of ``workers``
single-threaded worker processes (BLAS pinned to one thread by the nanny's pre-spawn environment,
``OPENBLAS_NUM_THREADS=MKL_NUM_THREADS=OMP_NUM_THREADS=1``), or the scheduler at ``scheduler``
(``tcp://HOST:PORT``) — or, with ``workers=0``, runs them in this process. Each row depends only on
its point (noise and weights are seeded per point, the batched loop never mixes members), so the
file is the same whatever the batch size, worker count or cluster. Rows are written in point order
as batches finish; at most ``2 x workers`` batches are in flight, so memory does not grow with the
sweep.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from firmware_model.config import ControllerConfig
from hil.core.metrics import RunMetrics
from hil.core.plant import Plant
from hil.core.settings import SimSettings
from hil.studies.batched import BatchedLoop, BatchMember, member_of
from hil.studies.fixed_point import analyse_loop
from hil.studies.sweep_grid import DEFAULT_BATCH_SIZE, SweepSpec, check_spec, columns_of, points, settings_of

RESULTS_FILE = "results.parquet"
"""Points per batch: large enough to amortise numpy's per-call cost, small enough for the CPU caches."""

SETTING_TYPES: dict[str, pa.DataType] = {
    "q": pa.float64(), "r": pa.float64(), "s": pa.float64(), "learning_rate": pa.float64(), "cost": pa.string(),
    "tip_blend": pa.float64(), "strain_rate_weight": pa.float64(), "c3b": pa.float64(),
    "velocity_estimator": pa.string(), "weight_seed": pa.int64(), "length_m": pa.float64(), "gauges": pa.int64(),
    "ei_factor": pa.float64(), "tip_mass_factor": pa.float64(), "modal_damping": pa.float64(), "seed": pa.int64(),
    "velocity_weight": pa.string(), "controller": pa.string(), "reference": pa.string(), "duration_s": pa.float64(),
    "integrator": pa.string(), "fidelity": pa.string(), "modes": pa.int64(), "hub_friction": pa.float64(),
    "torque_limit_nm": pa.float64(), "realistic_sensors": pa.bool_(), "untuned": pa.bool_(),
}
METRIC_TYPES: dict[str, pa.DataType] = {
    "converged": pa.bool_(), "verdict": pa.string(), "reason": pa.string(), "horizon": pa.string(),
    "rise_time_s": pa.float64(), "overshoot_pct": pa.float64(), "undershoot_pct": pa.float64(),
    "settling_time_s": pa.float64(), "steady_state_error_rad": pa.float64(), "rms_error_rad": pa.float64(),
    "peak_torque_nm": pa.float64(), "dwell_peak_to_peak_rad": pa.float64(), "dwell_torque_hf_rms_nm": pa.float64(),
    "steps": pa.int64(), "settled_steps": pa.int64(), "verdict_first_step": pa.int64(),
    "verdict_last_step": pa.int64(), "verdict_start_s": pa.float64(), "verdict_end_s": pa.float64(),
    "dwell_s": pa.float64(), "first_mode_hz": pa.float64(), "chatter_limit_nm": pa.float64(),
    "fixed_point_radius": pa.float64(), "envelope_fault": pa.bool_(), "frozen_at_s": pa.float64(),
}
SCHEMA = pa.schema([("index", pa.int64())] + list(SETTING_TYPES.items()) + list(METRIC_TYPES.items()))
"""One row per point: its index in the sweep, its settings (``flexlink sim`` names), its verdict."""


@dataclass(frozen=True)
class Job:
    """One point of a sweep: its ``index``, ``settings`` and the settings ``columns`` of its row."""

    index: int
    settings: SimSettings
    columns: dict[str, Any]


def jobs_of(spec: SweepSpec) -> list[Job]:
    """Every point's job, checked (``ValueError`` names the first bad setting and its point)."""
    check_spec(spec)
    jobs = []
    for index, point in enumerate(points(spec)):
        try:
            settings = settings_of(point, spec.options)
        except ValueError as err:
            raise ValueError(f"sweep point {point}: {err}") from None
        jobs.append(Job(index, settings, columns_of(point, settings, spec.options)))
    return jobs


def batches(jobs: Sequence[Job], batch_size: int = DEFAULT_BATCH_SIZE) -> list[list[Job]]:
    """Jobs grouped by what a batch shares (reference, duration, modes, gauges), cut into ``batch_size`` pieces."""
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or not 1 <= batch_size <= 100_000:
        raise ValueError(f"batch_size = {batch_size!r} is not allowed; allowed an integer 1 <= batch_size <= 100000")
    groups: dict[tuple, list[Job]] = {}
    for job in jobs:
        s = job.settings
        groups.setdefault((s.reference, s.duration_s, s.plant.beam.n_modes, len(s.plant.gauge_xi), s.plant.period_s),
                          []).append(job)
    return [group[i:i + batch_size] for group in groups.values() for i in range(0, len(group), batch_size)]


def metric_columns(metrics: RunMetrics) -> dict[str, Any]:
    """The verdict columns of a row (``METRIC_TYPES``): the run's figures, its last complete step's dwell,
    the number of steps and settled steps, and why the verdict is not "converged" (the first unsettled judged step)."""
    steps = metrics.steps
    complete = [s for s in steps if s.complete]
    last = complete[-1] if complete else steps[-1]
    first_step, last_step = metrics.verdict_steps or (None, None)
    judged = steps[first_step - 1:last_step] if first_step is not None else ()
    unsettled = [s.reason for s in judged if not s.settled]
    reason = metrics.verdict if metrics.verdict in ("diverged", "too short") else (unsettled[0] if unsettled else "settled")
    window = metrics.verdict_window_s or (None, None)
    return {
        "converged": metrics.converged, "verdict": metrics.verdict, "reason": reason, "horizon": metrics.horizon,
        "rise_time_s": metrics.rise_time_s, "overshoot_pct": metrics.overshoot_pct,
        "undershoot_pct": metrics.undershoot_pct, "settling_time_s": metrics.settling_time_s,
        "steady_state_error_rad": metrics.steady_state_error_rad, "rms_error_rad": metrics.rms_error_rad,
        "peak_torque_nm": metrics.peak_torque_nm, "dwell_peak_to_peak_rad": last.dwell_peak_to_peak_rad,
        "dwell_torque_hf_rms_nm": last.dwell_torque_hf_rms_nm, "steps": len(steps),
        "settled_steps": sum(s.settled for s in steps), "verdict_first_step": first_step,
        "verdict_last_step": last_step, "verdict_start_s": window[0], "verdict_end_s": window[1],
        "dwell_s": metrics.dwell_s, "first_mode_hz": metrics.first_mode_hz, "chatter_limit_nm": metrics.chatter_limit_nm,
    }


@functools.lru_cache(maxsize=4096)
def _radius(plant: Plant, config: ControllerConfig) -> float:
    return float(analyse_loop(plant, config).radius)


def fixed_point_radius(member: BatchMember) -> float:
    """Largest |z| (below Nyquist) of the member's learned fixed-point law on its plant (cached per law:
    the initial weights do not enter it)."""
    return _radius(member.plant, dataclasses.replace(member.config, weight_seed=0))


def run_batch(jobs: Sequence[Job]) -> list[dict[str, Any]]:
    """Run one batch (jobs sharing reference, duration, modes and gauges); one row per job, in job order."""
    members = [member_of(job.settings) for job in jobs]
    loop = BatchedLoop(members, jobs[0].settings.reference)
    results = loop.run(jobs[0].settings.duration_s)
    return [
        {"index": job.index} | job.columns | metric_columns(metrics) | {
            "fixed_point_radius": fixed_point_radius(member),
            "envelope_fault": bool(loop.faulted[i] and not loop.frozen[i]),
            "frozen_at_s": None if not loop.frozen[i] else float(loop.frozen_at_s[i]),
        }
        for i, (job, member, metrics) in enumerate(zip(jobs, members, results))
    ]


@dataclass
class SweepSummary:
    """What a finished sweep says: counts per verdict, time, where the rows went, the best converged points."""

    configurations: int = 0
    verdicts: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    workers: int = 0
    batches: int = 0
    results_path: Path | None = None
    best: list[dict[str, Any]] = field(default_factory=list)

    @property
    def converged(self) -> int:
        """Points whose verdict is "converged"."""
        return self.verdicts.get("converged", 0)

    @property
    def configs_per_s(self) -> float:
        """Points per wall-clock second."""
        return self.configurations / self.wall_s if self.wall_s > 0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"configurations": self.configurations, "converged": self.converged, "verdicts": dict(self.verdicts),
                "wall_s": self.wall_s, "configs_per_s": self.configs_per_s, "workers": self.workers,
                "batches": self.batches, "results": None if self.results_path is None else str(self.results_path)}


def best_key(row: dict[str, Any]) -> tuple[float, float, int]:
    """Sort key of the best converged points: shortest settling, then smallest overshoot, then index."""
    return (row["settling_time_s"] if row["settling_time_s"] is not None else float("inf"), row["overshoot_pct"],
            row["index"])


def run_sweep(jobs: Sequence[Job], out_dir: Path | None = None, workers: int = 0, scheduler: str | None = None,
              batch_size: int = DEFAULT_BATCH_SIZE, keep_best: int = 0,
              on_progress: Callable[[int, int], None] | None = None) -> SweepSummary:
    """Run every job (see the module docstring); rows to ``out_dir / RESULTS_FILE`` when ``out_dir`` is given.

    workers: 0 runs in this process; N > 0 starts a Dask ``LocalCluster`` of N workers unless ``scheduler``
    names a running one. keep_best: how many of the best converged rows to keep in the summary
    (``best_key``). ``on_progress(done, total)`` after each batch is written.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers <= 1024:
        raise ValueError(f"workers = {workers!r} is not allowed; allowed an integer 0 <= workers <= 1024")
    pieces = batches(jobs, batch_size)
    summary = SweepSummary(workers=workers, batches=len(pieces))
    writer = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        summary.results_path = out_dir / RESULTS_FILE
        writer = pq.ParquetWriter(summary.results_path, SCHEMA)
    best: list[tuple] = []  # heap of the keep_best best converged rows, worst on top
    start = time.perf_counter()
    try:
        results = _local(pieces) if workers == 0 and scheduler is None else _dask(pieces, workers, scheduler)
        for rows in results:
            for row in rows:
                summary.verdicts[row["verdict"]] = summary.verdicts.get(row["verdict"], 0) + 1
                if keep_best and row["converged"]:
                    heapq.heappush(best, (*(-v for v in best_key(row)), row))
                    if len(best) > keep_best:
                        heapq.heappop(best)
            summary.configurations += len(rows)
            if writer is not None:
                writer.write_table(pa.Table.from_pylist(rows, schema=SCHEMA))
            if on_progress is not None:
                on_progress(summary.configurations, len(jobs))
    finally:
        if writer is not None:
            writer.close()
    summary.wall_s = time.perf_counter() - start
    summary.best = sorted((entry[-1] for entry in best), key=best_key)
    return summary


def _local(pieces: Sequence[list[Job]]) -> Iterator[list[dict[str, Any]]]:
    for piece in pieces:
        yield run_batch(piece)


def _dask(pieces: Sequence[list[Job]], workers: int, scheduler: str | None) -> Iterator[list[dict[str, Any]]]:
    """Batches on Dask, yielded in batch order; at most two per worker in flight."""
    from distributed import Client, LocalCluster, wait

    if scheduler is not None:
        client, cluster = Client(scheduler), None
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        in_flight = max(2, 2 * len(client.scheduler_info()["workers"]))
        futures = {}
        submitted = 0
        for next_out in range(len(pieces)):
            while submitted < len(pieces) and submitted < next_out + in_flight:
                futures[submitted] = client.submit(run_batch, pieces[submitted], pure=False)
                submitted += 1
            future = futures.pop(next_out)
            wait(future)
            yield future.result()
            future.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def worker_environment() -> dict[str, str]:
    """The BLAS thread variables of this process (what a worker reports; ``"unset"`` when absent)."""
    return {name: os.environ.get(name, "unset") for name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS")}
