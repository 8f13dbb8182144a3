"""Cost of one ``flexctl_step``: x86-64 instructions (callgrind) and emulated Cortex-M4 / M0+ cycles.

    python benchmarks/bench_c_step.py [--steps N] [--emu-steps N] [--json] [--profile]

Two golden files of the default configuration drive both measurements: one where every step
learns (the worst case: forward, backprop, update and the weight integrity check) and one
with learning off.

1. x86-64, gcc -O2: ``golden_runner`` replays them under ``valgrind --tool=callgrind
   --toggle-collect=flexctl_step``; instructions inside ``flexctl_step`` divided by steps;
   repeatable to the instruction (same binary, same inputs).
2. Cortex-M4 and Cortex-M0+, ``arm-none-eabi-gcc -mcpu=<cpu> -mthumb -O2``: the same sources
   linked into a bare-metal ELF and run in unicorn (``firmware_model.cortex_m``);
   every executed instruction of ``flexctl_step`` and its callees (libgcc helpers included)
   is counted and costed with the core's TRM timings (``--profile`` prints the table, the
   per-function profile and the instruction mix), zero-wait-state memory assumed. Every
   emulated step is checked against the golden record (torque, state, weight CRC).

3. SecOC (``flexlink_secoc.c``): ``flexlink_secoc_verify`` of one sensor sample's authenticator
   (SensorFrame + SensorStrain, 26 authenticated bytes, as the controller checks it after the step)
   and ``flexlink_secoc_mac`` of one ModeCommand (18 bytes), on golden frames from
   ``hil.can.secoc`` (every emulated MAC must equal Python's ``cryptography`` CMAC), M4 and M0+, the
   default (T-table) AES and the byte-oriented reference (``-DFLEXLINK_SECOC_AES_REFERENCE``); the
   learning step + verify against the budget at 8 ms and 1 ms (``secoc_fit``).

``--json`` prints one JSON object (``callgrind_*``, ``m4_*``, ``m0plus_*``, budget; SecOC:
``m4_cycles_secoc_verify``, ``m4_cycles_secoc_mac_mode_command``, ``m0plus_*``, ``*_reference``,
``secoc_fit``) instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from firmware_model.c_arm import stack_depth
from firmware_model.c_bundle import build_host, write_generated
from firmware_model.c_golden import golden_bytes, steady_scenario
from firmware_model.config import ControllerConfig
from hil.can.protocol import DBC_PATH
from hil.can.secoc import sensor_auth_every

if TYPE_CHECKING:
    from firmware_model.cortex_m import SecocVector

M4_HZ = 170e6
BUDGET_FRACTION = 0.01
SECOC_M4_HZ = 168e6
"""The clock the SecOC budget figures are given at (an STM32F4-class M4)."""
SECOC_PERIODS_S = (0.008, 0.001)
SECOC_REFERENCE_FLAG = "-DFLEXLINK_SECOC_AES_REFERENCE"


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
    from firmware_model.cortex_m import profile_golden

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


def supervisor_cost(config: ControllerConfig, steps: int, build_root: Path) -> dict[str, float]:
    """Cortex-M4 cycles per learning ``flexctl_step`` with the learning supervisor (``config``) and without
    (``supervisor_enabled=False``), each on its own golden of the same steady learning inputs; the mean
    (snapshots every ``snapshot_steps`` included) and the maximum."""
    from firmware_model.cortex_m import profile_golden

    out: dict[str, float] = {}
    for label, cfg in (("with", config), ("without", dataclasses.replace(config, supervisor_enabled=False))):
        data = golden_bytes(cfg, None, steps, 5, source=steady_scenario(True))
        profile, _ = profile_golden(cfg, "cortex-m4", data, build_root)
        out[f"m4_cycles_learning_{label}_supervisor"] = round(profile.per_call()[1], 1)
        out[f"m4_max_cycles_learning_{label}_supervisor"] = max(profile.per_call_cycles)
    return out


def secoc_vectors(n: int, seed: int = 12) -> tuple[bytes, list[SecocVector], list[SecocVector]]:
    """(raw key, sensor-sample vectors, ModeCommand vectors): ``n`` of each, MACs by ``hil.can.secoc``
    (``cryptography`` AES-CMAC), FVs rising from 1 as the receiver sees them."""
    import random

    from firmware_model.cortex_m import SecocVector
    from hil.can.protocol import Encoder
    from hil.can.secoc import Key, authenticated_data

    rng = random.Random(seed)
    raw = rng.randbytes(16)
    key = Key(raw)
    plant, host = Encoder(0), Encoder(0)
    sensor, mode = [], []
    for fv in range(1, n + 1):
        frames = [plant.encode("SensorFrame", {"encoder_counts": rng.randrange(-30_000, 30_000),
                                               "strain_adc_0": rng.randrange(-2_000, 2_000)}),
                  plant.encode("SensorStrain", {"strain_adc_1": rng.randrange(-2_000, 2_000)})]
        sensor.append(SecocVector(frames[0].arbitration_id, b"".join(bytes(f.data) for f in frames), fv,
                                  key.mac(authenticated_data(frames, fv))))
        frame = host.encode("ModeCommand", {"command": rng.randrange(1, 5)})
        mode.append(SecocVector(frame.arbitration_id, bytes(frame.data), fv, key.mac(authenticated_data([frame], fv))))
    return raw, sensor, mode


def emulated_secoc(config: ControllerConfig, build_root: Path, calls: int = 50) -> dict[str, object]:
    """Cycles per ``flexlink_secoc_verify`` (sensor sample) and per ``flexlink_secoc_mac`` (ModeCommand)
    on M4 and M0+, default and reference AES, each checked against Python's MACs."""
    from firmware_model.cortex_m import profile_secoc

    raw, sensor, mode = secoc_vectors(calls)
    out: dict[str, object] = {}
    for cpu, key in (("cortex-m4", "m4"), ("cortex-m0plus", "m0plus")):
        for suffix, flags in (("", ()), ("_reference", (SECOC_REFERENCE_FLAG,))):
            verify, _, _ = profile_secoc(config, cpu, raw, sensor, build_root, flags)
            _, mac, _ = profile_secoc(config, cpu, raw, mode, build_root, flags)
            out[f"{key}_cycles_secoc_verify{suffix}"] = round(verify.per_call()[1], 1)
            if key == "m4":  # the pipeline refill P = 1..3 (2 modelled), as for the step
                refills = verify.refills / verify.calls
                out[f"m4_cycles_secoc_verify{suffix}_p1"] = round(verify.per_call()[1] - refills, 1)
                out[f"m4_cycles_secoc_verify{suffix}_p3"] = round(verify.per_call()[1] + refills, 1)
            out[f"{key}_max_cycles_secoc_verify{suffix}"] = max(verify.per_call_cycles)
            out[f"{key}_cycles_secoc_mac_mode_command{suffix}"] = round(mac.per_call()[1], 1)
            out[f"{key}_profile_secoc_verify{suffix}"] = verify
    return out


def secoc_fit(step_cycles: dict[str, float], verify_cycles: float, budget_cycles: float) -> list[dict[str, object]]:
    """Learning step + one sensor verify against ``budget_cycles`` and the period at ``SECOC_M4_HZ``, for
    each period of ``SECOC_PERIODS_S`` (``step_cycles``: label -> cycles of the learning step). At 1 ms
    every second sample is authenticated (``hil.can.secoc.sensor_auth_every``): the worst sample carries
    the whole verify, the mean one half of it."""
    rows = []
    for period_s in SECOC_PERIODS_S:
        every = sensor_auth_every(period_s)
        for label, step in step_cycles.items():
            worst = step + verify_cycles
            rows.append({"period_s": period_s, "step": label, "step_cycles": step, "verify_cycles": verify_cycles,
                         "authenticated_every": every, "worst_cycles": round(worst, 1),
                         "mean_cycles": round(step + verify_cycles / every, 1),
                         "period_cycles": period_s * SECOC_M4_HZ,
                         "worst_share_of_period": round(worst / (period_s * SECOC_M4_HZ), 4),
                         "worst_us": round(worst / SECOC_M4_HZ * 1e6, 1),
                         "fits_budget": worst <= budget_cycles, "over_budget_cycles": round(worst - budget_cycles, 1)})
    return rows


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
            sup = supervisor_cost(config, args.emu_steps, tmp / "emu")
            result.update(sup)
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
            text.append(f"  Cortex-M4 learning step with / without the learning supervisor: "
                        f"{sup['m4_cycles_learning_with_supervisor']:.1f} / {sup['m4_cycles_learning_without_supervisor']:.1f} "
                        f"cycles (max {sup['m4_max_cycles_learning_with_supervisor']} / "
                        f"{sup['m4_max_cycles_learning_without_supervisor']}; a snapshot every "
                        f"{round(config.supervisor_snapshot_s / config.period_s)} learning steps)")
            if args.profile:
                from firmware_model.cortex_m import timing_table

                for cpu in ("cortex-m4", "cortex-m0plus"):
                    text += ["", timing_table(cpu)]
                for key in ("m4", "m0plus", "m4_hwcrc"):
                    for label in golden:
                        text += ["", f"{label}:", emu[f"{key}_profile_{label}"].report(16)]
            sec = emulated_secoc(config, tmp / "emu")
            text.append("SecOC on Cortex-M, cycles per call (T-table AES / byte-oriented reference), MACs equal "
                        "to Python's:")
            for key, cpu in (("m4", "Cortex-M4"), ("m0plus", "Cortex-M0+")):
                text.append(f"  {cpu:10s} flexlink_secoc_verify (sensor sample, 26 B) "
                            f"{sec[f'{key}_cycles_secoc_verify']:8.1f} / {sec[f'{key}_cycles_secoc_verify_reference']:8.1f}"
                            f"; flexlink_secoc_mac (ModeCommand, 18 B) {sec[f'{key}_cycles_secoc_mac_mode_command']:8.1f}"
                            f" / {sec[f'{key}_cycles_secoc_mac_mode_command_reference']:8.1f}")
            fit = secoc_fit({"software CRC": emu["m4_cycles_learning"], "CRC unit": emu["m4_hwcrc_cycles_learning"]},
                            sec["m4_cycles_secoc_verify"], budget)
            result["secoc_m4_hz"] = SECOC_M4_HZ
            result["secoc_fit"] = fit
            for row in fit:
                text.append(f"  {row['period_s'] * 1e3:.0f} ms, {row['step']:12s}: step + verify {row['worst_cycles']:8.1f} "
                            f"cycles = {row['worst_us']:6.1f} us at {SECOC_M4_HZ / 1e6:.0f} MHz = "
                            f"{100 * row['worst_share_of_period']:4.1f} % of the period; "
                            f"{'fits' if row['fits_budget'] else 'over'} the {budget:.0f}-cycle budget "
                            f"({row['over_budget_cycles']:+.0f})")
            if args.profile:
                text += ["", "flexlink_secoc_verify:", sec["m4_profile_secoc_verify"].report(8)]
            for k, v in {**emu, **sec}.items():
                result[k] = v.as_dict() if hasattr(v, "as_dict") else v
        arm = tmp / "bundle"
        if shutil.which("arm-none-eabi-gcc") is not None:
            write_generated(arm, config, None, DBC_PATH)
            subprocess.run(["make", "-C", str(arm), "-s", "cortex-m4"], check=True, capture_output=True)
            depth, _ = stack_depth(sorted((arm / "build" / "cortex-m4").glob("*.ci")), "flexctl_step")
            result["m4_stack_bytes"] = depth
            text.append(f"  worst stack depth of flexctl_step on Cortex-M4: {depth} bytes")
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_c_step.json
        publish("bench_c_step", result, indent=2)
    else:
        print("\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
