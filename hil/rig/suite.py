"""HIL test suites: scenario files and folders collected into cases, run on rigs of their own, one result each.

``collect(paths, keyword, **overrides)`` turns scenario files (a folder: every ``*.toml`` in it,
sorted) into ``SuiteCase``s: one per file, or one per combination of the file's ``[suite]``
table (``hil.rig.scenario.SuiteGrid``, named ``name[length_m=0.4,seed=1]``), with the overrides
(``timing``, ``duration_s``; ``hil.rig.scenario.with_overrides``) applied and every case checked
(``scenario_from_dict``) before anything runs; ``keyword`` keeps the cases whose name contains it
(case-insensitive, pytest's ``-k`` in its simplest form). A bad file, a case name used twice or a
keyword that selects nothing is a ``ValueError`` naming the file and the field.

``run_suite(cases, out_dir, channels)`` runs each case with ``hil.rig.run.run_hil`` in a worker
process of its own (``spawn``: the orchestrator wants the main thread of its process, for its
signal handling), at most ``len(channels)`` at a time, each on a rig's bus (``hil.rig.rigs``), and
writes each case's report beside its MCAP (``hil.logs.report``): ``out_dir/<case>/run.mcap``,
``run.report.md``, ``run.loop.png``, ``run.timing.png``. Real-time cases never share the CPU
unless asked (``check_parallel``).

A case's status: ``passed`` (every criterion held), ``failed`` (a criterion failed), ``invalid``
(a harness overrun voided the run: ``docs/verdict.md``) or ``error`` (the case raised, e.g. a bus
that would not open; its traceback is kept). ``SuiteResult.exit_code``: 0 when every case passed,
1 when any failed or raised, else 3 when any was invalid (the command line's 2, bad arguments, is
raised before anything runs).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import re
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from hil.core.errors import EXIT_FAILED, EXIT_INVALID
from hil.logs.report import build_report, write_report
from hil.rig.rigs import RigPool
from hil.rig.run import run_hil
from hil.rig.scenario import read_scenario_file, scenario_from_dict, suite_cases, with_overrides

SCENARIO_SUFFIXES = (".toml", ".json")
PASSED, FAILED, INVALID, ERROR = "passed", "failed", "invalid", "error"
STATUSES = (PASSED, FAILED, INVALID, ERROR)


@dataclasses.dataclass(frozen=True)
class SuiteCase:
    """One test case: its name, the scenario file it comes from and its resolved scenario dict."""

    name: str
    source: Path
    data: dict[str, Any]

    @property
    def directory_name(self) -> str:
        """The case's run directory under the suite's ``--out``: its name with ``[],`` and the like as ``_``."""
        return case_directory(self.name)


@dataclasses.dataclass(frozen=True)
class CaseResult:
    """A case that ran: status (``STATUSES``), wall time [s], run directory, bus channel, the run's
    summary (None when it raised), failure messages, the error (type, message, traceback) when it
    raised, and the report files by role (``report``, ``loop``, ``timing``)."""

    case: SuiteCase
    status: str
    time_s: float
    out_dir: Path
    channel: str
    summary: dict[str, Any] | None = None
    failures: tuple[str, ...] = ()
    error: tuple[str, str, str] | None = None
    files: dict[str, Path] = dataclasses.field(default_factory=dict)

    @property
    def mcap(self) -> Path:
        """The case's MCAP log (it may be absent when the case raised before logging)."""
        return self.out_dir / "run.mcap"

    @property
    def criteria(self) -> list[dict[str, Any]]:
        """The run's criteria (name, limit, measured, passed); none when it raised."""
        return list((self.summary or {}).get("criteria", []))


@dataclasses.dataclass(frozen=True)
class SuiteResult:
    """Every case's result in collection order, the suite's wall time [s], start (UTC), timing and parallelism."""

    cases: tuple[CaseResult, ...]
    time_s: float
    started: datetime
    timing: str
    parallel: int

    def count(self, status: str) -> int:
        """How many cases ended with ``status``."""
        return sum(result.status == status for result in self.cases)

    @property
    def exit_code(self) -> int:
        """0 every case passed, 1 any failed or raised, 3 any invalid and none failed (module docstring)."""
        if self.count(FAILED) or self.count(ERROR):
            return EXIT_FAILED
        return EXIT_INVALID if self.count(INVALID) else 0


def case_directory(name: str) -> str:
    """A file-name-safe form of a case name: ``nominal[length_m=0.4,seed=1]`` -> ``nominal_length_m=0.4_seed=1``."""
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", name).strip("_") or "case"


def scenario_files(paths: Sequence[Path]) -> list[Path]:
    """The scenario files ``paths`` name, in order: a file itself, a folder every ``*.toml`` in it, sorted."""
    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.glob("*.toml"))
            if not found:
                raise ValueError(f"{path}: the folder holds no *.toml scenario")
            files += found
        elif path.is_file():
            if path.suffix not in SCENARIO_SUFFIXES:
                raise ValueError(f"{path}: not a scenario file (allowed {', '.join(SCENARIO_SUFFIXES)})")
            files.append(path)
        else:
            raise ValueError(f"{path}: no such scenario file or folder")
    return files


def collect(paths: Sequence[Path], keyword: str | None = None, **overrides: Any) -> list[SuiteCase]:
    """The checked cases of ``paths`` whose name contains ``keyword`` (see the module docstring)."""
    cases: list[SuiteCase] = []
    for path in scenario_files(paths):
        cases += _file_cases(path, overrides)
    _check_unique(cases)
    if keyword is not None:
        cases = [case for case in cases if keyword.lower() in case.name.lower()]
        if not cases:
            raise ValueError(f"-k {keyword!r}: no case name contains it")
    return cases


def _file_cases(path: Path, overrides: dict[str, Any]) -> list[SuiteCase]:
    """The cases of one scenario file, each checked; a ``ValueError`` names the file (and the case)."""
    try:
        expanded = suite_cases(read_scenario_file(path))
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    cases = []
    for name, data in expanded:
        data = with_overrides(data, **overrides)
        try:
            scenario_from_dict(data)
        except ValueError as err:
            raise ValueError(f"{path}: case {name}: {err}") from None
        cases.append(SuiteCase(name, path, data))
    return cases


def _check_unique(cases: list[SuiteCase]) -> None:
    seen: dict[str, SuiteCase] = {}
    for case in cases:
        other = seen.setdefault(case.directory_name, case)
        if other is not case:
            raise ValueError(f"{case.source}: case {case.name}: the name is taken by {other.name} of "
                             f"{other.source}; give the scenario another name")


def check_parallel(parallel: int, timing: str, allow_shared_cpu: bool) -> None:
    """``ValueError`` unless ``parallel`` >= 1 and, for real-time cases, 1 or ``allow_shared_cpu``.

    Two real-time cases at once share the host's CPUs: each one's deadline misses and round trips
    would then measure the other as much as the code under test. Lock-step cases wait for every
    answer, so sharing costs them wall time only.
    """
    if parallel < 1:
        raise ValueError(f"--parallel {parallel}: allowed an integer >= 1")
    if timing == "realtime" and parallel > 1 and not allow_shared_cpu:
        raise ValueError(f"--parallel {parallel}: real-time cases would share the CPU and judge each other's "
                         "load; run them one at a time or add --allow-shared-cpu")


def run_suite(cases: Sequence[SuiteCase], out_dir: Path, channels: Sequence[str], timing: str,
              key_file: Path | None = None, on_result: Callable[[CaseResult], None] | None = None) -> SuiteResult:
    """Run ``cases``, ``len(channels)`` at a time, each on a free rig's channel (module docstring);
    ``on_result`` is called with each result as its case ends (in the order they end)."""
    started, start_s = datetime.now(timezone.utc), time.monotonic()
    out_dir.mkdir(parents=True, exist_ok=True)
    pool, pending = RigPool(list(channels)), list(enumerate(cases))
    results: dict[int, CaseResult] = {}
    running: dict[Future[CaseResult], tuple[int, str]] = {}
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=len(channels), mp_context=context) as executor:
        while pending or running:
            while pending and pool.free:
                index, case = pending.pop(0)
                channel = pool.take()
                future = executor.submit(run_case, case, channel, out_dir / case.directory_name, key_file)
                running[future] = (index, channel)
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                index, channel = running.pop(future)
                pool.give_back(channel)
                results[index] = future.result()
                if on_result is not None:
                    on_result(results[index])
    return SuiteResult(tuple(results[i] for i in range(len(cases))), time.monotonic() - start_s, started,
                       timing, len(channels))


def run_case(case: SuiteCase, channel: str, out_dir: Path, key_file: Path | None = None) -> CaseResult:
    """Run one case on ``channel`` into ``out_dir`` and write its report; a case that raises is an ``error``."""
    start_s = time.monotonic()
    try:
        result = run_hil(scenario_from_dict(case.data), channel, out_dir, key_file=key_file)
        files = write_report(build_report(result.mcap, result.digest), out_dir)
    except Exception as err:  # noqa: BLE001  (a case that raises is reported, the suite goes on)
        return CaseResult(case, ERROR, time.monotonic() - start_s, out_dir, channel,
                          error=(type(err).__name__, str(err), traceback.format_exc()))
    summary = result.summary
    status = INVALID if summary["invalid"] else PASSED if result.passed else FAILED
    return CaseResult(case, status, time.monotonic() - start_s, out_dir, channel, summary,
                      tuple(summary["failures"]), files=files)
