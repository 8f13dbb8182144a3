"""docs/measurements.md is generated: regenerating it from the committed results gives the committed page,
and every results file says which command produced it, when, where and under what load."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

_SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "measurements.py"
_SPEC = importlib.util.spec_from_file_location("measurements", _SCRIPT)
measurements = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(measurements)

RESULTS = sorted(measurements.RESULTS_DIR.glob("*.json"))


def test_the_page_is_what_the_committed_results_give():
    assert measurements.PAGE.read_text() == measurements.render(), \
        "docs/measurements.md is hand-edited or stale: run python benchmarks/measurements.py"


def test_there_are_results():
    assert RESULTS


@pytest.mark.parametrize("path", RESULTS, ids=lambda p: p.stem)
def test_every_results_file_names_its_command_date_machine_and_load(path):
    record = json.loads(path.read_text())
    meta = record["meta"]
    assert meta["command"].startswith("python benchmarks/bench_") and "--json" in meta["command"].split()
    assert meta["finished_utc"] and meta["machine"]["cpu_count"] and meta["machine"]["platform"]
    assert len(meta["load_average_1_5_15"]) == 3
    assert "result" in record


@pytest.mark.parametrize("path", RESULTS, ids=lambda p: p.stem)
def test_every_results_file_comes_from_a_benchmark_that_publishes_it(path):
    names = measurements.published_names()
    assert path.stem in names
    assert names[path.stem].name == json.loads(path.read_text())["meta"]["command"].split()[1].split("/")[-1]


def test_every_json_benchmark_publishes_through_the_helper():
    scripts = {p.name for p in measurements.HERE.glob("bench_*.py") if "--json" in p.read_text()}
    assert scripts == {p.name for p in measurements.published_names().values()}
