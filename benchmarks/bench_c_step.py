"""Cost of one ``flexctl_step``: x86-64 instructions (callgrind) and a Cortex-M4 cycle estimate.

    python benchmarks/bench_c_step.py [--steps N]

1. x86-64, gcc -O2: ``golden_runner`` replays two golden files of the default configuration
   under ``valgrind --tool=callgrind --toggle-collect=flexctl_step`` — one where every step
   learns (the worst case: forward, backprop, update and two weight CRCs) and one with
   learning off. Instructions inside ``flexctl_step`` divided by steps; repeatable to the
   instruction (same binary, same inputs).
2. Cortex-M4 estimate: the same sources compiled for x86-64 and for Cortex-M4 (-O2, Thumb-2,
   soft-float ABI); over the functions reachable from ``flexctl_step`` (GCC call graphs),
   M4 instructions per step = x86 instructions per step x (M4 / x86 static instruction
   count), and cycles = that x the mean cycles per instruction of the M4 code under the
   Cortex-M4 TRM timings (ALU/MUL/SMULL/SMLAL 1, LDR 2, LDRD/LDM/POP 1+N, taken branch
   2-4 -> 3 for half the conditional ones, wait-state-free memory). An estimate, not a
   measurement: the budget check keeps a 2x margin to 1 % of the 8 ms period at 170 MHz.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from firmware_model.c_arm import stack_depth
from firmware_model.c_bundle import build_host, write_generated
from firmware_model.c_golden import golden_bytes
from firmware_model.config import ControllerConfig
from firmware_model.interface import Measurement
from hil.protocol import DBC_PATH

M4_HZ = 170e6
BUDGET_FRACTION = 0.01


def steady(learning: bool):
    """A scenario source: armed and enabled, learning on/off, small random sensor values."""

    def source(config: ControllerConfig, steps: int, seed: int):
        rng = np.random.default_rng(seed)
        ops = [1, 2, 6 if learning else 7]
        for _ in range(steps):
            m = Measurement(int(rng.integers(-2000, 2000)), (int(rng.integers(-500, 500)),), int(rng.integers(-500, 500)))
            yield (ops.pop(0) if ops else 0), m

    return source


def callgrind_per_step(runner: Path, golden: Path, steps: int) -> float:
    """Instructions executed inside flexctl_step per call."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        subprocess.run(
            ["valgrind", "--tool=callgrind", "--toggle-collect=flexctl_step", f"--callgrind-out-file={out}",
             str(runner), str(golden)],
            check=True, capture_output=True, text=True,
        )
        totals = re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(), re.M)
    return int(totals.group(1)) / steps


def _functions(objdump: str) -> dict[str, list[str]]:
    """Function name -> its instruction mnemonics, from ``objdump -d`` output."""
    funcs: dict[str, list[str]] = {}
    current = None
    for line in objdump.splitlines():
        head = re.match(r"^[0-9a-f]+ <([^>]+)>:$", line)
        if head:
            current = funcs.setdefault(head.group(1), [])
        elif current is not None:
            cols = line.split("\t")
            if len(cols) >= 3 and re.match(r"^\s*[0-9a-f]+:$", cols[0]):
                current.append(cols[2].split()[0] if cols[2].split() else "")
    return funcs


def _reachable(ci_dir: Path, root: str) -> set[str]:
    edges: dict[str, set[str]] = {}
    for path in ci_dir.glob("*.ci"):
        for src, dst in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', path.read_text()):
            edges.setdefault(src, set()).add(dst)
    seen, todo = set(), [root]
    while todo:
        node = todo.pop()
        if node not in seen:
            seen.add(node)
            todo += edges.get(node, ())
    return {n.split(":")[-1] for n in seen}


def m4_cycles_per_instruction(mnemonics: list[str]) -> float:
    """Mean Cortex-M4 cycles of an instruction mix (TRM timings, see module docstring)."""
    total = 0.0
    for m in mnemonics:
        base = m.split(".")[0]
        if base in ("ldrd", "strd"):
            total += 3
        elif base.startswith("ldr"):
            total += 2
        elif base in ("push", "pop", "ldm", "ldmia", "stm", "stmia", "stmdb"):
            total += 4  # 1 + N, N about 3 registers
        elif base in ("bl", "blx", "bx"):
            total += 3
        elif base == "b" or (base.startswith("b") and len(base) == 3 and base not in ("bic", "bfi", "bfc")):
            total += 2 if base == "b" else 2.0  # taken 2-4 (pipeline refill), not taken 1: 2 on average
        elif base in ("cbz", "cbnz"):
            total += 2
        elif base in ("sdiv", "udiv"):
            total += 7
        else:
            total += 1
    return total / max(len(mnemonics), 1)


def static_counts(config: ControllerConfig, work: Path) -> dict[str, object]:
    """Static instruction counts of the step call tree on x86-64 and Cortex-M4, M4 mix CPI, stack."""
    write_generated(work, config, None, DBC_PATH)
    x86 = work / "build" / "x86"
    x86.mkdir(parents=True, exist_ok=True)
    for src in ("flexctl.c", "fixed.c", "tables.c"):
        subprocess.run(
            ["gcc", "-std=c99", "-O2", f"-DFLEXCTL_MAX_HIDDEN={config.hidden_units}", "-fcallgraph-info=su",
             "-c", "-o", str(x86 / src.replace(".c", ".o")), str(work / src)],
            check=True, cwd=work,
        )
    subprocess.run(["make", "-C", str(work), "-s", "cortex-m4"], check=True, capture_output=True)
    arm = work / "build" / "cortex-m4"
    counts = {}
    mixes = []
    for name, objdump, folder in (("x86", "objdump", x86), ("m4", "arm-none-eabi-objdump", arm)):
        funcs = {}
        for obj in folder.glob("*.o"):
            if obj.stem in ("flexctl", "fixed", "tables"):
                funcs.update(_functions(subprocess.run([objdump, "-d", str(obj)], check=True, capture_output=True, text=True).stdout))
        names = _reachable(folder, "flexctl_step")
        used = [f for f in funcs if f in names or f.split(".")[0] in names]
        counts[name] = sum(len(funcs[f]) for f in used)
        if name == "m4":
            mixes = [m for f in used for m in funcs[f]]
    depth, _ = stack_depth(sorted(arm.glob("*.ci")), "flexctl_step")
    return {"x86_static": counts["x86"], "m4_static": counts["m4"], "m4_cpi": m4_cycles_per_instruction(mixes), "m4_stack": depth}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per callgrind run (default 2000)")
    args = parser.parse_args()
    if shutil.which("valgrind") is None:
        print("valgrind not installed", file=sys.stderr)
        return 2
    config = ControllerConfig()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runner = build_host(config, tmp / "host") / "build" / "golden_runner"
        per_step = {}
        for label, learning in (("learning", True), ("frozen", False)):
            path = tmp / f"{label}.golden"
            path.write_bytes(golden_bytes(config, None, args.steps, 5, source=steady(learning)))
            per_step[label] = callgrind_per_step(runner, path, args.steps)
        print(f"x86-64 gcc -O2, instructions per flexctl_step (callgrind, {args.steps} steps, H = {config.hidden_units}):")
        for label, ir in per_step.items():
            print(f"  {label:9s} {ir:9.1f}")
        if shutil.which("arm-none-eabi-gcc") is None:
            print("arm-none-eabi-gcc not installed: no Cortex-M4 estimate "
                  "(apt-get update && apt-get install -y gcc-arm-none-eabi)")
            return 0
        s = static_counts(config, tmp / "bundle")
        ratio = s["m4_static"] / s["x86_static"]
        budget = config.period_s * M4_HZ * BUDGET_FRACTION
        print(f"Cortex-M4 estimate (static instructions of the step call tree: M4 {s['m4_static']}, "
              f"x86 {s['x86_static']}, ratio {ratio:.2f}; M4 mix {s['m4_cpi']:.2f} cycles/instruction):")
        for label, ir in per_step.items():
            cycles = ir * ratio * s["m4_cpi"]
            print(f"  {label:9s} {ir * ratio:9.0f} instructions, {cycles:9.0f} cycles = {cycles / M4_HZ * 1e6:6.1f} us "
                  f"at 170 MHz = {cycles / budget * 100:5.1f} % of the 1 % budget ({budget:.0f} cycles)")
        print(f"  worst stack depth of flexctl_step on Cortex-M4: {s['m4_stack']} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
