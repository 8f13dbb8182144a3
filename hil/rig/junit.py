"""A suite's JUnit XML (``flexlink hil suite --junit FILE``), written with the stdlib's ``xml.etree``.

The layout CI servers and ``junitparser`` read (the de-facto JUnit/xUnit schema)::

    <testsuites name="flexlink hil suite" tests=5 failures=1 errors=0 skipped=0 time=41.2>
      <testsuite name="flexlink hil suite" tests=5 failures=1 errors=0 skipped=0 time=41.2
                 timestamp="2026-12-24T02:40:00" hostname="...">
        <properties>  timing, parallel </properties>
        <testcase name="nominal[length_m=0.4]" classname="nominal" file="hil/rig/scenarios/nominal.toml" time=12.3>
          <properties>
            <property name="criterion: converged" value="FAIL: <measured> (limit <limit>)"/>   one per criterion
            <property name="channel" .../> <property name="transport" .../> <property name="mcap" .../>
          </properties>
          <failure type="failed" message="the failures, '; '-joined">every criterion, one a line</failure>
          <system-out>the run directory and report files</system-out>
        </testcase>

A ``failed`` case has a ``<failure>``; an ``invalid`` one (a harness overrun voided it) an
``<error type="invalid">`` with the same message and text; one that raised an ``<error>`` of the
exception's type with its traceback. ``time`` is wall time [s]; ``tests`` counts every case,
``failures`` the failed, ``errors`` the invalid and the raised.
"""

from __future__ import annotations

import socket
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from hil.rig.suite import ERROR, FAILED, INVALID, CaseResult, SuiteResult

SUITE_NAME = "flexlink hil suite"


def criterion_line(criterion: dict[str, Any]) -> str:
    """``pass: <measured> (limit <limit>)`` or ``FAIL: ...`` (as ``flexlink hil run`` lists them)."""
    return f"{'pass' if criterion['passed'] else 'FAIL'}: {criterion['measured']} (limit {criterion['limit']})"


def junit_tree(result: SuiteResult) -> ET.ElementTree:
    """The ``<testsuites>`` document of ``result`` (see the module docstring)."""
    counts = _counts(result)
    root = ET.Element("testsuites", name=SUITE_NAME, **counts)
    suite = ET.SubElement(root, "testsuite", name=SUITE_NAME, **counts,
                          timestamp=result.started.replace(tzinfo=None).isoformat(timespec="seconds"),
                          hostname=socket.gethostname())
    _properties(suite, {"timing": result.timing, "parallel": str(result.parallel)})
    for case in result.cases:
        _testcase(suite, case)
    ET.indent(root)
    return ET.ElementTree(root)


def write_junit(result: SuiteResult, path: Path) -> Path:
    """Write the JUnit XML of ``result`` to ``path`` (UTF-8, with the XML declaration)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    junit_tree(result).write(path, encoding="utf-8", xml_declaration=True)
    return path


def _counts(result: SuiteResult) -> dict[str, str]:
    return {"tests": str(len(result.cases)), "failures": str(result.count(FAILED)),
            "errors": str(result.count(INVALID) + result.count(ERROR)), "skipped": "0",
            "time": f"{result.time_s:.3f}"}


def _properties(parent: ET.Element, values: dict[str, str]) -> None:
    properties = ET.SubElement(parent, "properties")
    for name, value in values.items():
        ET.SubElement(properties, "property", name=name, value=value)


def _testcase(suite: ET.Element, result: CaseResult) -> None:
    case = result.case
    element = ET.SubElement(suite, "testcase", name=case.name, classname=case.source.stem,
                            file=str(case.source), time=f"{result.time_s:.3f}")
    values = {f"criterion: {c['name']}": criterion_line(c) for c in result.criteria}
    summary = result.summary or {}
    values |= {"channel": result.channel, "transport": str(summary.get("transport", "n/a")),
               "mcap": str(result.mcap)}
    _properties(element, values)
    listing = "\n".join(f"{c['name']}: {criterion_line(c)}" for c in result.criteria)
    if result.status == FAILED:
        ET.SubElement(element, "failure", type=FAILED, message="; ".join(result.failures)).text = listing
    elif result.status == INVALID:
        ET.SubElement(element, "error", type=INVALID, message="; ".join(result.failures)).text = listing
    elif result.status == ERROR and result.error is not None:
        kind, message, trace = result.error
        ET.SubElement(element, "error", type=kind, message=message).text = trace
    files = [f"{role} {path}" for role, path in result.files.items()]
    ET.SubElement(element, "system-out").text = "\n".join([f"run directory {result.out_dir}", *files])
