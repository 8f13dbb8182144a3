"""One source for the C/Python contract (firmware_model.c_contract): a side changed alone fails here.

The checked-in ``flexctl_contract.h`` is the generated text; the host compiler's ``offsetof`` /
``sizeof`` of every member equal the ctypes mirrors; the ``struct`` layout the emulator reads
equals ctypes; the controllers' status and telemetry keys are the table's.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import pytest

from firmware_model.c_bundle import C_DIR
from firmware_model.c_contract import (GAIN_FIELDS, HEADER, STATUS_FIELDS, STATUS_STRUCT, TELEMETRY_KEYS,
                                       contract_header, gains_ctypes, status_ctypes, status_from_bytes)
from firmware_model.config import ControllerConfig
from firmware_model.fixed_controller import FixedController, FixedParams


def test_checked_in_header_is_the_generated_one() -> None:
    assert HEADER.read_text() == contract_header(), "run: python -m firmware_model.c_contract"


def test_no_hand_written_copy_of_the_structs() -> None:
    for path in C_DIR.glob("*.[ch]"):
        if path != HEADER:
            text = path.read_text()
            assert "} flexctl_status_t;" not in text and "} flexctl_gains_t;" not in text, path.name


def _offsets_program() -> str:
    lines = ["#include <stddef.h>", "#include <stdio.h>", '#include "flexctl.h"', "int main(void)", "{"]
    for struct_name, fields in (("flexctl_status_t", STATUS_FIELDS), ("flexctl_gains_t", GAIN_FIELDS)):
        lines.append(f'    printf("{struct_name} sizeof %u\\n", (unsigned)sizeof({struct_name}));')
        lines += [f'    printf("{struct_name} {f.name} %u\\n", (unsigned)offsetof({struct_name}, {f.name}));' for f in fields]
    return "\n".join([*lines, "    return 0;", "}", ""])


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no host gcc")
def test_ctypes_offsets_equal_the_c_offsetof(tmp_path: Path) -> None:
    (tmp_path / "offsets.c").write_text(_offsets_program())
    exe = tmp_path / "offsets"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-I", str(C_DIR), "-o", str(exe), str(tmp_path / "offsets.c")],
                   check=True, capture_output=True, text=True)
    c_side = {tuple(line.split()[:2]): int(line.split()[2]) for line in
              subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.splitlines()}
    py_side = {}
    for struct_name, mirror, fields in (("flexctl_status_t", status_ctypes(), STATUS_FIELDS),
                                        ("flexctl_gains_t", gains_ctypes(), GAIN_FIELDS)):
        py_side[(struct_name, "sizeof")] = ctypes.sizeof(mirror)
        py_side.update({(struct_name, f.name): getattr(mirror, f.name).offset for f in fields})
    assert py_side == c_side
    assert STATUS_STRUCT.size == c_side[("flexctl_status_t", "sizeof")]


def test_struct_layout_equals_ctypes() -> None:
    status = status_ctypes()(*range(1, len(STATUS_FIELDS) + 1))
    assert status_from_bytes(bytes(status)) == {f.name: k for k, f in enumerate(STATUS_FIELDS, 1)}


def test_controllers_report_the_table() -> None:
    ctl = FixedController(ControllerConfig())
    assert list(ctl.status()) != [] and set(ctl.status()) == {f.name for f in STATUS_FIELDS}
    assert tuple(ctl.telemetry()) == TELEMETRY_KEYS


def test_gains_are_fixed_params_fields() -> None:
    params = FixedParams.from_config(ControllerConfig())
    assert all(hasattr(params, f.name) for f in GAIN_FIELDS)
