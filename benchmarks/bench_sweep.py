"""Sweep speed in one run: batched vs one-run loop, Dask 2 workers vs 1, 10,000 x 100 s, batch memory.

- ``batched_speedup``: configurations per second of ``BatchedLoop`` at N = ``--batch`` (1,000) over those
  of ``simulate()`` (the one-run loop, as ``flexlink sim`` runs it), both for the same simulated time,
  same machine, same process (float ANN, 0.4 m tuned settings, RK4, 10-s steps).
- ``dask_2_workers_speedup``: wall time of the same ``--dask-configs`` (2,000) sweep on a Dask
  ``LocalCluster`` with 1 worker over the one with 2 (clusters started and warmed up before timing).
  BLAS is pinned to one thread per worker: the nanny's pre-spawn environment sets
  ``OPENBLAS_NUM_THREADS=MKL_NUM_THREADS=OMP_NUM_THREADS=1`` (the workers report it, ``worker_blas``),
  and this process sets the same before numpy loads.
- ``sweep_10000_measured_wall_s``: 10,000 configurations x ``--long-duration-s`` (5 s) on 2 workers, measured
  (short runs: the per-configuration set-up is a large part of it, so it does not scale to 100 s).
- ``sweep_10k_100s_wall_s`` (with ``--full`` only): the wall time of the sweep of 10,000 configurations of
  100 s each, measured whole, on a warmed-up 2-worker ``LocalCluster``, batches of 1,000 (``run_sweep``'s
  ``wall_s``: batches out, rows back); ``sweep_10k_100s_jobs_s`` the time to build and check the 10,000
  jobs before it (``jobs_of``); ``sweep_10k_100s_configs_per_s``; ``sweep_10k_100s_worker_cpu_s``: the CPU
  time of the busier worker process over the sweep (on a host shared with other work the wall time grows
  with the load; this does much less). ``--full-configs 2000`` measures 2,000 x 100 s instead (keys
  ``sweep_2000_100s_*``); ``--full-only`` runs nothing else (and prints, never publishes).
- ``batch_state_mb_10000``: peak traced memory (``tracemalloc``: numpy's arrays included) of one
  batch of 10,000 while it runs, construction of the batch included.
- ``load_average``: the host's 1-minute load average at the end (the figures are only comparable on a quiet host).

``--rate-only`` measures only the first three keys (seconds, not minutes), ``--repeat K`` times in turn, and
prints them (never publishes).

    python benchmarks/bench_sweep.py [--json] [--full [--full-configs 10000] [--full-only]] [--batch 1000]
                                     [--duration-s 4] [--dask-configs 2000] [--rate-only [--repeat K]]
"""

from __future__ import annotations

import os

for _name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ[_name] = "1"

import argparse  # noqa: E402
from dataclasses import dataclass  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

from hil.studies.batched import BatchedLoop, member_of  # noqa: E402
from hil.studies.simulate import simulate  # noqa: E402
from hil.studies.sweep import jobs_of, run_sweep, worker_environment  # noqa: E402
from hil.studies.sweep_grid import OPTIONS, SweepSpec  # noqa: E402

REFERENCE = "square:0.5:20"


def spec(configs: int, duration_s: float) -> SweepSpec:
    """``configs`` points at 0.4 m (tuned), differing in weight seed and Q, ``duration_s`` each."""
    return SweepSpec({"weight_seed": tuple(range(configs))}, OPTIONS | {"duration_s": duration_s, "reference": REFERENCE})


def one_run_rate(duration_s: float, runs: int = 3) -> float:
    """Configurations per second of ``simulate()`` for runs of ``duration_s``, after one untimed run (first-call
    costs: lazy imports, caches; the batched rate excludes its construction likewise)."""
    jobs = jobs_of(spec(runs, duration_s))
    simulate(jobs[0].settings)
    start = time.perf_counter()
    for job in jobs:
        simulate(job.settings)
    return runs / (time.perf_counter() - start)


def batched_rate(n: int, duration_s: float) -> float:
    """Configurations per second of one ``BatchedLoop`` of ``n`` for ``duration_s`` (construction excluded)."""
    members = [member_of(job.settings) for job in jobs_of(spec(n, duration_s))]
    loop = BatchedLoop(members, REFERENCE)
    start = time.perf_counter()
    loop.run(duration_s)
    return n / (time.perf_counter() - start)


@dataclass
class DaskRun:
    """One timed sweep on a LocalCluster: wall time [s] of ``run_sweep``, a worker's BLAS variables, the CPU time [s]
    of the busiest worker process during it (what the wall time would be on idle cores), the time [s] ``jobs_of``
    took to build its jobs."""

    wall_s: float
    environment: dict
    worker_cpu_s: float
    jobs_s: float


def dask_run(workers: int, configs: int, duration_s: float, batch_size: int) -> DaskRun:
    """A ``configs`` x ``duration_s`` sweep on a warmed-up LocalCluster of ``workers``."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        environment = next(iter(client.run(worker_environment).values()))
        run_sweep(jobs_of(spec(2 * workers, 0.5)), scheduler=cluster.scheduler_address, workers=workers, batch_size=1)
        start = time.perf_counter()
        jobs = jobs_of(spec(configs, duration_s))
        jobs_s = time.perf_counter() - start
        cpu_before = client.run(time.process_time)
        summary = run_sweep(jobs, scheduler=cluster.scheduler_address, workers=workers, batch_size=batch_size)
        cpu_after = client.run(time.process_time)
    return DaskRun(summary.wall_s, environment, max(cpu_after[w] - cpu_before[w] for w in cpu_after), jobs_s)


def full_sweep(configs: int) -> dict:
    """The ``--full`` keys: ``configs`` x 100 s on 2 workers, measured whole (``sweep_10k_100s_*`` for 10,000)."""
    run = dask_run(2, configs, 100.0, 1000)
    name = "sweep_10k_100s" if configs == 10_000 else f"sweep_{configs}_100s"
    return {f"{name}_wall_s": run.wall_s, f"{name}_jobs_s": run.jobs_s, f"{name}_configs_per_s": configs / run.wall_s,
            f"{name}_worker_cpu_s": run.worker_cpu_s, f"{name}_load_average": os.getloadavg()[0]}


def batch_memory_mb(n: int) -> float:
    """Peak traced memory [MB] of building and running (0.4 s) one batch of ``n``."""
    jobs = jobs_of(spec(n, 0.4))
    tracemalloc.start()
    loop = BatchedLoop([member_of(job.settings) for job in jobs], REFERENCE)
    loop.run(0.4)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--duration-s", type=float, default=4.0, help="simulated time of the rate runs [s]")
    parser.add_argument("--dask-configs", type=int, default=2000)
    parser.add_argument("--dask-duration-s", type=float, default=10.0)
    parser.add_argument("--long-duration-s", type=float, default=5.0, help="simulated time of the 10,000 sweep [s]")
    parser.add_argument("--full", action="store_true",
                        help="also run the whole sweep of 10,000 configurations x 100 s on 2 workers and report its "
                             "wall time (sweep_10k_100s_wall_s; minutes)")
    parser.add_argument("--full-configs", type=int, default=10_000, help="configurations of the --full sweep")
    parser.add_argument("--full-only", action="store_true", help="run only the --full sweep; print, do not publish")
    parser.add_argument("--rate-only", action="store_true",
                        help="measure only the one-run and batched rates and their ratio; print, do not publish")
    parser.add_argument("--repeat", type=int, default=1, help="--rate-only: measurements in turn")
    args = parser.parse_args()
    if args.rate_only:
        for _ in range(args.repeat):
            single, batched = one_run_rate(args.duration_s), batched_rate(args.batch, args.duration_s)
            print(f"one_run_configs_per_s {single:.4g}  batched_configs_per_s {batched:.4g}  "
                  f"batched_speedup {batched / single:.4g}  load_average {os.getloadavg()[0]:.2f}", flush=True)
        return
    if args.full_only:
        for key, value in full_sweep(args.full_configs).items():
            print(f"{key:34s} {value:.4g}")
        return
    single = one_run_rate(args.duration_s)
    batched = batched_rate(args.batch, args.duration_s)
    one = dask_run(1, args.dask_configs, args.dask_duration_s, 500).wall_s
    two_workers = dask_run(2, args.dask_configs, args.dask_duration_s, 500)
    two, environment = two_workers.wall_s, two_workers.environment
    long_wall = dask_run(2, 10_000, args.long_duration_s, 1000).wall_s
    result = {
        "one_run_configs_per_s": single,
        "batched_configs_per_s": batched,
        "batched_speedup": batched / single,
        "batch": args.batch,
        "rate_duration_s": args.duration_s,
        "dask_1_worker_wall_s": one,
        "dask_2_workers_wall_s": two,
        "dask_2_workers_speedup": one / two,
        "dask_configs": args.dask_configs,
        "dask_duration_s": args.dask_duration_s,
        "worker_blas": environment,
        "sweep_10000_measured_wall_s": long_wall,
        "sweep_10000_measured_duration_s": args.long_duration_s,
        "batch_state_mb_10000": batch_memory_mb(10_000),
    }
    if args.full:
        result |= full_sweep(args.full_configs)
    result["load_average"] = os.getloadavg()[0]
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_sweep.json
        publish("bench_sweep", result)
        return
    for key, value in result.items():
        print(f"{key:34s} {value:.4g}" if isinstance(value, float) else f"{key:34s} {value}")


if __name__ == "__main__":
    main()
