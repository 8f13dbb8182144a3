"""Cost of one ``flexctl_step``: x86-64 instructions (callgrind) and emulated Cortex-M4 / M0+ cycles.

    python benchmarks/bench_c_step.py [--steps N] [--emu-steps N] [--json] [--profile]

Two golden files of the default configuration drive both measurements: one where every step
learns (the worst case: forward, backprop, update and the weight integrity check) and one
with learning off.

1. x86-64, gcc -O2: ``golden_runner`` replays them under ``valgrind --tool=callgrind
   --toggle-collect=flexctl_step``; instructions inside ``flexctl_step`` divided by steps;
   repeatable to the instruction (same binary, same inputs).
2. Cortex-M4 and Cortex-M0+, ``arm-none-eabi-gcc -mcpu=<cpu> -mthumb -O2``: the same sources
   linked into a bare-metal ELF and run in unicorn (``firmware_model.cortex_m_emulator``);
   every executed instruction of ``flexctl_step`` and its callees (libgcc helpers included)
   is counted and costed with the core's TRM timings (``--profile`` prints the table, the
   per-function profile and the instruction mix), zero-wait-state memory assumed. Every
   emulated step is checked against the golden record (torque, state, weight CRC).

``--json`` prints one JSON object (``callgrind_*``, ``m4_*``, ``m0plus_*``, budget) instead.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from firmware_model.c_arm import stack_depth
from firmware_model.c_bundle import build_host, write_generated
from firmware_model.c_golden import golden_bytes, steady_scenario
from firmware_model.config import ControllerConfig
from hil.can.protocol import DBC_PATH

M4_HZ = 170e6
BUDGET_FRACTION = 0.01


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


def emulated(config: ControllerConfig, golden: dict[str, bytes], build_root: Path, cflags: str = "") -> dict[str, object]:
    """Per-step executed instructions and cycles on Cortex-M4 and M0+ (learning and frozen)."""
    from firmware_model.cortex_m_emulator import profile_golden

    out: dict[str, object] = {}
    for cpu, key, hw in (("cortex-m4", "m4", False), ("cortex-m0plus", "m0plus", False), ("cortex-m4", "m4_hwcrc", True)):
        for label, data in golden.items():
            profile, _ = profile_golden(config, cpu, data, build_root, hw_crc=hw, extra_cflags=cflags.split())
            ins, cyc = profile.per_call()
            out[f"{key}_instructions_{label}"] = round(ins, 1)
            out[f"{key}_cycles_{label}"] = round(cyc, 1)
            out[f"{key}_max_cycles_{label}"] = max(profile.per_call_cycles)
            if key.startswith("m4"):  # the pipeline refill P = 1..3 (2 modelled)
                refills = profile.refills / profile.calls
                out[f"{key}_cycles_{label}_p1"] = round(cyc - refills, 1)
                out[f"{key}_cycles_{label}_p3"] = round(cyc + refills, 1)
            out[f"{key}_profile_{label}"] = profile
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per callgrind run (default 2000)")
    parser.add_argument("--emu-steps", type=int, default=200, help="steps per emulated run (default 200)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--profile", action="store_true", help="print the timing tables and per-function profiles")
    parser.add_argument("--cflags", default="", help="extra Cortex-M compiler flags for a what-if (e.g. -O3)")
    args = parser.parse_args()
    config = ControllerConfig()
    budget = config.period_s * M4_HZ * BUDGET_FRACTION
    result: dict[str, object] = {"hidden_units": config.hidden_units, "budget_cycles": budget, "m4_hz": M4_HZ}
    text: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if shutil.which("valgrind") is None:
            text.append("valgrind not installed: no callgrind figures")
        else:
            runner = build_host(config, tmp / "host") / "build" / "golden_runner"
            text.append(f"x86-64 gcc -O2, instructions per flexctl_step (callgrind, {args.steps} steps, "
                        f"H = {config.hidden_units}):")
            for label, learning in (("learning", True), ("frozen", False)):
                path = tmp / f"{label}.golden"
                path.write_bytes(golden_bytes(config, None, args.steps, 5, source=steady_scenario(learning)))
                ir = callgrind_per_step(runner, path, args.steps)
                result[f"callgrind_{label}"] = round(ir, 1)
                text.append(f"  {label:9s} {ir:9.1f}")
        if shutil.which("arm-none-eabi-gcc") is None:
            text.append("arm-none-eabi-gcc not installed: no Cortex-M figures "
                        "(apt-get update && apt-get install -y gcc-arm-none-eabi)")
        else:
            golden = {label: golden_bytes(config, None, args.emu_steps, 5, source=steady_scenario(learning))
                      for label, learning in (("learning", True), ("frozen", False))}
            emu = emulated(config, golden, tmp / "emu", args.cflags)
            result["cflags_extra"] = args.cflags
            text.append(f"Cortex-M, arm-none-eabi-gcc -O2 -mthumb, emulated (unicorn), executed instructions and "
                        f"TRM cycles per flexctl_step ({args.emu_steps - 3} steps after arming, zero wait states):")
            for key, cpu in (("m4", "Cortex-M4"), ("m0plus", "Cortex-M0+"), ("m4_hwcrc", "M4+CRC unit")):
                for label in golden:
                    ins, cyc = emu[f"{key}_instructions_{label}"], emu[f"{key}_cycles_{label}"]
                    line = (f"  {cpu:10s} {label:9s} {ins:9.1f} instructions, {cyc:9.1f} cycles "
                            f"(max {emu[f'{key}_max_cycles_{label}']})")
                    if key.startswith("m4"):
                        line += f" [P=1..3: {emu[f'{key}_cycles_{label}_p1']:.0f}..{emu[f'{key}_cycles_{label}_p3']:.0f}]"
                        line += (f" = {cyc / M4_HZ * 1e6:6.1f} us at 170 MHz = {cyc / budget * 100:5.1f} % of the "
                                 f"1 % budget ({budget:.0f} cycles)")
                    text.append(line)
            if args.profile:
                from firmware_model.cortex_m_emulator import timing_table

                for cpu in ("cortex-m4", "cortex-m0plus"):
                    text += ["", timing_table(cpu)]
                for key in ("m4", "m0plus", "m4_hwcrc"):
                    for label in golden:
                        text += ["", f"{label}:", emu[f"{key}_profile_{label}"].report(16)]
            for k, v in emu.items():
                result[k] = v.as_dict() if hasattr(v, "as_dict") else v
        arm = tmp / "bundle"
        if shutil.which("arm-none-eabi-gcc") is not None:
            write_generated(arm, config, None, DBC_PATH)
            subprocess.run(["make", "-C", str(arm), "-s", "cortex-m4"], check=True, capture_output=True)
            depth, _ = stack_depth(sorted((arm / "build" / "cortex-m4").glob("*.ci")), "flexctl_step")
            result["m4_stack_bytes"] = depth
            text.append(f"  worst stack depth of flexctl_step on Cortex-M4: {depth} bytes")
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print("\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
