"""cppcheck and its MISRA C:2012 addon on the exported bundle: every finding is a recorded deviation.

The Cortex-M4 build of the default configuration is analysed (the sources ``make cortex-m4``
compiles, with the macros that build defines); each (finding id, file) count must equal the one
in ``firmware_model/c/misra_deviations.txt``, whose records are justified in ``docs/misra.md``.
A new finding fails; so does one that went away (shrink the list).
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import pytest

from firmware_model.c_bundle import export_bundle
from firmware_model.config import ControllerConfig
from hil.can.protocol import DBC_PATH

ROOT = Path(__file__).resolve().parents[2]
DEVIATIONS = ROOT / "firmware_model" / "c" / "misra_deviations.txt"
DOC = ROOT / "docs" / "misra.md"

CPPCHECK_VERSION = "Cppcheck 2.10"
"""The version the deviation list was made with (Debian bookworm); another one reports differently."""

MCU_SOURCES = (
    "flexctl.c", "flexctl_supervisor.c", "flexctl_crc.c", "flexctl_friction.c", "fixed.c", "tables.c", "flexctl_tables.c",
    "flexlink_can.c", "flexlink_e2e.c", "flexlink_secoc.c", "flexlink_nvm.c", "flexlink_app.c", "emu_harness.c",
    "board/startup_m4.c", "board/board_emu.c", "board/board_hil.c", "board/board_drive.c",
)
"""The Makefile's ARM_SRC (CORE_SRC, CAN_SRC, flexlink_app.c), the emulator image's harness (EMU_SRC adds
emu_harness.c) and the application image's board layers (IMAGE_SRC, both boards); the headers come in
through them (``-I.``: the board files include the bundle's headers)."""


def cppcheck_command(hidden_units: int) -> list[str]:
    """The analysis, run in the bundle directory: the Cortex-M4 build's configuration only (-D/-U)."""
    return [
        "cppcheck", "--enable=all", "--std=c99", "--inline-suppr", "--addon=misra",
        "--platform=arm32-wchar_t4", "--suppress=missingIncludeSystem",
        f"-DFLEXCTL_MAX_HIDDEN={hidden_units}", "-D__GNUC__=12", "-D__ARM_ARCH_7EM__=1",
        "-D__BYTE_ORDER__=1234", "-D__ORDER_LITTLE_ENDIAN__=1234",
        "-U__ARM_ARCH_6M__", "-UFLEXCTL_HAL_CRC32_EXTERNAL",
        "--template={file}:{line}:{severity}:{id}:{message}", "-q", "-I.",
        *MCU_SOURCES,
    ]


def read_deviations(path: Path = DEVIATIONS) -> dict[tuple[str, str], tuple[int, str]]:
    """``(finding id, file) -> (allowed count, deviation record)`` from the checked-in list."""
    allowed: dict[tuple[str, str], tuple[int, str]] = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        if len(fields) != 4 or not fields[2].isdigit():
            raise ValueError(f"{path.name}:{number}: want '<id> <file> <count> <record>', got {line!r}")
        key = (fields[0], fields[1])
        if key in allowed:
            raise ValueError(f"{path.name}:{number}: {key} listed twice")
        allowed[key] = (int(fields[2]), fields[3])
    return allowed


_FINDING = re.compile(r"^([^:\s]+):(\d+):(\w+):([\w.-]+):")


def findings(output: str) -> list[tuple[str, str, int]]:
    """``(id, file, line)`` of every finding cppcheck printed with the template above."""
    found = []
    for line in output.splitlines():
        m = _FINDING.match(line)
        if m:
            found.append((m.group(4), Path(m.group(1)).name, int(m.group(2))))
    return found


def test_deviation_records_are_in_the_doc() -> None:
    """Every record the list cites has a row in docs/misra.md, and the doc gives the exact command."""
    doc = DOC.read_text()
    records = {record for _, record in read_deviations().values()}
    missing = sorted(r for r in records if not re.search(rf"^\| {re.escape(r)} \|", doc, re.M))
    assert not missing, f"deviation records without a row in docs/misra.md: {missing}"
    assert shlex.join(cppcheck_command(ControllerConfig().hidden_units)) in doc
    assert CPPCHECK_VERSION in doc


@pytest.mark.skipif(shutil.which("cppcheck") is None, reason="cppcheck is not installed (apt-get install cppcheck)")
def test_bundle_findings_are_the_recorded_deviations(tmp_path: Path) -> None:
    version = subprocess.run(["cppcheck", "--version"], check=True, capture_output=True, text=True).stdout.strip()
    if version != CPPCHECK_VERSION:
        pytest.skip(f"the deviation list was made with {CPPCHECK_VERSION}; {version} reports differently")
    config = ControllerConfig()
    export_bundle(tmp_path, config, None, DBC_PATH, golden_steps=0)
    run = subprocess.run(cppcheck_command(config.hidden_units), cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    found = findings(run.stdout + run.stderr)
    assert found, f"cppcheck reported nothing at all (did the MISRA addon run?):\n{run.stderr}"
    counts = Counter((rule, name) for rule, name, _ in found)
    allowed = read_deviations()

    new = sorted((key, n, allowed.get(key, (0, ""))[0]) for key, n in counts.items() if n > allowed.get(key, (0, ""))[0])
    fewer = sorted((key, counts.get(key, 0), limit) for key, (limit, _) in allowed.items() if counts.get(key, 0) < limit)
    report = []
    for (rule, name), n, limit in new:
        lines = sorted(line for r, f, line in found if (r, f) == (rule, name))
        report.append(f"NEW: {rule} in {name}: {n} found, {limit} allowed (lines {lines}): fix it or record a deviation")
    for (rule, name), n, limit in fewer:
        report.append(f"GONE: {rule} in {name}: {n} found, {limit} listed: shrink firmware_model/c/misra_deviations.txt")
    assert not report, "\n".join(report)
