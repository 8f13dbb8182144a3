"""The firmware image in the loop: its budgets on the emulated board and the emulator's speed.

    python benchmarks/bench_pil.py [--duration-s 10] [--steps 300] [--no-qemu] [--json]

1. **Emulator speed** (always; the step is most of a control interrupt): the bundle's emulator harness
   (``make emu-cortex-m4``, CRC unit) runs ``--steps`` learning ``flexctl_step`` s of a golden record in
   unicorn five ways, host time per step p50/p99 [µs]: (a) a per-instruction hook costing each
   instruction (``image_runner.InsnCycles``), (b) a basic-block hook with per-block precomputed cycle costs
   (``image_runner.BlockCycles``) in Python, (b-native) the same with the hook in C
   (``image_runner.NativeBlockTrace``, what the runner uses), (b') the cost profiler of ``bench_c_step``
   (block hook, then every instruction accounted in Python per call), (c) no hook. Cycles of (b) and (b')
   must agree (the same model), and (b-native) too. QEMU (``qemu-system-arm -M netduinoplus2 -icount shift=0``, a Cortex-M4
   board) runs a counted loop image for its instructions per second beside unicorn's on the same image.
2. **Budgets of the image** (when ``make image`` exists, ``image_runner.image_target_available``): a
   lock-step ``hil run --controller pil`` of ``--duration-s`` on the UDS broker, learning on (the summary's
   ``pil``: ``isr_cycles_max``, ``isr_cycles_p99``, ``isr_instructions_max`` per sample, ``stack_bytes``,
   ``ram_bytes``, ``flash_bytes``, ``host_us_per_isr_p99``, ``clock_hz``), then the run's controller-bound
   frames replayed into the software-CRC build (``sw_crc_*``), the CRC-unit build (``hw_crc_*``, when the
   board layer drives the CRC unit; ``crc`` says which build the run's keys are) and the run's build without
   hooks (``host_us_per_isr_p99_nohook``).

Goals (CRC-unit build, 170 MHz): whole control work of a sample <= 20,000 cycles, stack <= 1 KB, RAM <= 8 KB,
flash <= 64 KB, host time per interrupt <= 1 ms p99. Cycles and instructions do not depend on the host's load;
host times do (the load average is in the result's metadata).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from firmware_model.c_golden import GoldenStep, apply_op, golden_bytes, read_golden, steady_scenario
from firmware_model.config import ControllerConfig
from firmware_model.cortex_m.image_runner import (
    CLOCK_HZ,
    BlockCycles,
    ImageRunner,
    InsnCycles,
    NativeBlockTrace,
    board_has_crc_unit,
    build_image,
    image_target_available,
)
from firmware_model.interface import Measurement

GOALS = {"isr_cycles_max": 20_000, "stack_bytes": 1024, "ram_bytes": 8192, "flash_bytes": 65536,
         "host_us_per_isr_p99": 1000.0}
QEMU_LOOP_ITERATIONS = 20_000_000
QEMU_LOOP_C = r"""
/* A counted loop, then semihosting SYS_EXIT: instructions per second of an emulator. */
extern unsigned _estack;
void reset(void);
__attribute__((section(".isr_vector"), used)) static void (*const vectors[2])(void) = {(void (*)(void))&_estack, reset};
volatile unsigned sink;
__attribute__((noinline)) void spin(unsigned n) { for (unsigned k = 0; k < n; k++) { sink = k; } }
__attribute__((noinline)) void hal_wait_for_interrupt(void) { __asm volatile("wfi"); }
void reset(void) {
    spin(%d);
    register unsigned r0 __asm("r0") = 0x18u; register unsigned r1 __asm("r1") = 0x20026u;
    __asm volatile("bkpt 0xab" : : "r"(r0), "r"(r1));
    for (;;) { hal_wait_for_interrupt(); }
}
"""
QEMU_LOOP_LD = """MEMORY { FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 0x00080000
         RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 0x00020000 }
_estack = ORIGIN(RAM) + LENGTH(RAM);
_stack_top = _estack; _stack_bottom = _estack - 0x400;
SECTIONS { .isr_vector : { KEEP(*(.isr_vector)) } > FLASH  .text : { *(.text*) *(.rodata*) } > FLASH
           .bss : { *(.bss*) *(COMMON) } > RAM }
"""


def _us(values: list[float]) -> dict[str, float]:
    return {"min": round(float(np.min(values)) * 1e6, 1), "p50": round(float(np.percentile(values, 50)) * 1e6, 1),
            "p99": round(float(np.percentile(values, 99)) * 1e6, 1)}


def emulator_speed(config: ControllerConfig, steps: int, build_root: Path) -> dict[str, object]:
    """Host time per learning ``flexctl_step`` in unicorn with each kind of instrumentation (module docstring, 1)."""
    import unicorn

    from firmware_model.cortex_m.controller import CortexMController

    _, items = read_golden(golden_bytes(config, None, steps + 3, 5, source=steady_scenario(True)))
    golden = [i for i in items if isinstance(i, GoldenStep)]
    out: dict[str, object] = {}
    cycles: dict[str, list[int]] = {}
    for mode in ("nohook", "native", "block", "insn", "profiler"):
        ctl = CortexMController(config, "cortex-m4", build_root=build_root, hw_crc=True)
        machine, trace = ctl.machine, []
        block, insn = BlockCycles(machine), InsnCycles(machine)
        native = NativeBlockTrace(machine.uc, NativeBlockTrace.available()) if mode == "native" else None
        if mode == "block":
            machine.uc.hook_add(unicorn.UC_HOOK_BLOCK, lambda uc, a, s, _: trace.append((a, s)))
        elif mode == "insn":
            machine.uc.hook_add(unicorn.UC_HOOK_CODE, insn.on_insn)
        elif mode == "profiler":
            profile = ctl.start_profile()
        machine.uc.ctl_flush_tb()  # blocks translated before a hook was added do not call it
        host_s, per_step = [], []
        for k, item in enumerate(golden):
            apply_op(ctl, item.op)
            for device in machine.memory_map.peripherals:
                device.take_wait_cycles()
            trace.clear()
            insn.reset()
            if native is not None:
                native.reset()
            started = time.perf_counter()
            cmd = ctl.step(Measurement(item.encoder_counts, item.strain_adc, item.setpoint_counts))
            stall = sum(device.take_wait_cycles() for device in machine.memory_map.peripherals) if mode != "profiler" else 0
            if mode == "native":
                per_step.append(block.cost_array(native.blocks(), machine._halt)[1] + stall)
            elif mode == "block":
                per_step.append(block.cost(trace, machine._halt)[1] + stall)
            elif mode == "insn":
                per_step.append(insn.total(machine._halt)[1] + stall)
            elapsed = time.perf_counter() - started
            if (cmd.torque_q15, ctl.weight_crc32) != (item.torque_q15, item.weight_crc32):
                raise RuntimeError(f"{mode}: the emulated step {k} differs from the golden record")
            if k >= 3:  # arming and the first, not yet learning, steps
                host_s.append(elapsed)
        if mode == "profiler":
            ctl.stop_profile()
            per_step = profile.per_call_cycles
        out[f"host_us_per_step_{mode}"] = _us(host_s)
        cycles[mode] = per_step[3:]
    if not cycles["native"] == cycles["block"] == cycles["profiler"]:
        raise RuntimeError("block-cost cycles differ from the profiler's on the same steps")
    out["step_cycles_mean"] = round(float(np.mean(cycles["block"])), 1)
    out["step_cycles_insn_hook_mean"] = round(float(np.mean(cycles["insn"])), 1)
    return out


def _loop_elf(build_root: Path, iterations: int) -> tuple[Path, Path]:
    """The counted-loop image (``QEMU_LOOP_C``) of ``iterations`` and its linker script."""
    build_root.mkdir(parents=True, exist_ok=True)
    src, ld, elf = build_root / f"loop{iterations}.c", build_root / "loop.ld", build_root / f"loop{iterations}.elf"
    src.write_text(QEMU_LOOP_C % iterations)
    ld.write_text(QEMU_LOOP_LD)
    subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-O2", "-nostdlib", "-ffreestanding", "-T", str(ld),
                    "-o", str(elf), str(src)], check=True, capture_output=True)
    return elf, ld


def _spin(runner: ImageRunner, iterations: int) -> tuple[float, int]:
    """(host seconds, instructions) of ``spin(iterations)`` called like a handler (``profile="off"``: 0 instructions)."""
    import struct

    a, uc = runner._arm, runner.machine.uc
    sp = 0x2001_FF00
    uc.mem_write(sp, struct.pack("<I", 0))
    runner._trace = []
    if runner._native is not None:
        runner._native.reset()
    uc.reg_write(a.UC_ARM_REG_R0, iterations)
    uc.reg_write(a.UC_ARM_REG_SP, sp)
    uc.reg_write(a.UC_ARM_REG_LR, runner.wfi_address | 1)
    started = time.perf_counter()
    uc.emu_start(runner.machine.address("spin") | 1, runner.wfi_address)
    elapsed = time.perf_counter() - started
    instructions = runner.block_cycles.cost(runner.last_trace(), runner.wfi_address)[0] if runner.profile == "block" else 0
    return elapsed, instructions


def _qemu_s(elf: Path) -> float:
    started = time.perf_counter()
    subprocess.run(["qemu-system-arm", "-M", "netduinoplus2", "-nographic", "-monitor", "none", "-serial", "none",
                    "-icount", "shift=0", "-semihosting-config", "enable=on,target=native", "-kernel", str(elf)],
                   check=True, capture_output=True, timeout=600)
    return time.perf_counter() - started


def qemu_speed(build_root: Path) -> dict[str, object]:
    """Instructions per second of QEMU (``-icount shift=0``, netduinoplus2, its start-up subtracted: a run of a
    1,000-iteration image) and of unicorn without hooks and with the block hook, on the same counted loop."""
    if shutil.which("qemu-system-arm") is None:
        return {"qemu": "qemu-system-arm not installed"}
    small, big = 1000, QEMU_LOOP_ITERATIONS
    elf, ld = _loop_elf(build_root, big)
    counted = ImageRunner(elf, ld, "hil", profile="block", native_trace=False)
    i1, i2 = _spin(counted, small)[1], _spin(counted, 2 * small)[1]
    instructions = i1 + (i2 - i1) * (big - small) // small  # the loop body is the same every iteration
    unicorn_s = _spin(ImageRunner(elf, ld, "hil", profile="off"), big)[0]
    block_s = _spin(counted, big // 20)[0] * 20
    native = ImageRunner(elf, ld, "hil", profile="block")
    native_s = _spin(native, big // 20)[0] * 20 if native._native is not None else None
    qemu_s = _qemu_s(elf) - _qemu_s(_loop_elf(build_root, small)[0])
    return {"loop_instructions": instructions, "unicorn_nohook_mips": round(instructions / unicorn_s / 1e6, 1),
            "unicorn_block_hook_mips": round(instructions / block_s / 1e6, 1),
            "unicorn_native_block_hook_mips": None if native_s is None else round(instructions / native_s / 1e6, 1),
            "qemu_icount_mips": round(instructions / qemu_s / 1e6, 1)}


def _controller_frames(mcap: Path, node_id: int) -> list:
    """The frames of a run the controller consumed (its receive filters), in bus order."""
    from hil.can.protocol import frame_id
    from hil.logs.mcap_log import logged_frames, read_run
    from hil.nodes.controller_node import HOST_MESSAGES
    from hil.nodes.drives.flexlink import FlexlinkLink

    ids = {frame_id(name, node_id) for name in HOST_MESSAGES + FlexlinkLink.messages}
    return [f for f, _ in logged_frames(read_run(mcap)) if f.arbitration_id in ids and not f.is_extended_id]


def replay(frames: list, config: ControllerConfig, raw_key: bytes, hw_crc: bool, profile: str,
           build_root: Path) -> dict[str, object]:
    """The recorded frames into a fresh image (lock-step clock on the frames' timestamps; a TICK after every
    frame followed by a quiet 0.5 ms, as the I/O loop polls): its budgets and TorqueCommand payloads."""
    from hil.can.protocol import DBC_PATH, frame_id
    from hil.nodes.controller_node import telemetry_defer_s
    from hil.nodes.pil_node import PilNode

    files = build_image(config, DBC_PATH, "hil", hw_crc=hw_crc, build_root=build_root)
    runner = ImageRunner(files.elf, files.linker_script, "hil", key=raw_key, hw_crc=True, profile=profile)
    wall = [frames[0].timestamp if frames else 0.0]
    node = PilNode(runner, config.period_s, lockstep=True, sensor_timeout_s=2.0, sizes=runner.sizes(files.map),
                   wall_s=lambda: wall[0])
    defer_s = telemetry_defer_s(config.period_s)
    torque_id, torques = frame_id("TorqueCommand"), []
    node.poll(wall[0])
    for k, frame in enumerate(frames):
        wall[0] = frame.timestamp
        out = node.on_frame(frame, frame.timestamp)
        if k + 1 == len(frames) or frames[k + 1].timestamp - frame.timestamp >= defer_s:
            out += node.poll(frame.timestamp)
        torques += [bytes(m.data) for m in out if m.arbitration_id == torque_id]
    return {"budgets": node.report()["pil"], "torques": torques}


def image_budgets(duration_s: float, build_root: Path, tmp: Path) -> dict[str, object]:
    """Module docstring, 2."""
    from hil.can.secoc import load_raw_key, write_key_file
    from hil.core.settings import prepare
    from hil.rig.run import run_hil
    from hil.rig.scenario import scenario_from_dict, with_overrides

    key_file = write_key_file(tmp / "secoc.key")
    scenario = scenario_from_dict(with_overrides({"name": "bench-pil", "controller": "pil", "timing": "lockstep",
                                                  "duration_s": duration_s, "pass": {"require_converged": False}}))
    started = time.perf_counter()
    result = run_hil(scenario, f"uds:{tmp / 'bus.sock'}", tmp / "run", key_file=key_file)
    wall_s = time.perf_counter() - started
    out: dict[str, object] = {**result.summary.get("pil", {}), "run_passed": result.passed,
                              "run_failures": result.summary["failures"], "lockstep_wall_s": round(wall_s, 1),
                              "lockstep_samples_per_s": round(result.summary["duration_s"] / scenario.settings.plant.period_s
                                                              / wall_s, 1)}
    config = prepare(scenario.settings).config
    frames = _controller_frames(result.mcap, scenario.node_id)
    raw_key = load_raw_key(key_file)
    unit_available = board_has_crc_unit()
    out["crc"] = "unit" if unit_available else "software (the board layer drives no CRC unit in this revision)"
    builds = {"sw_crc": replay(frames, config, raw_key, False, "block", build_root)}
    if unit_available:
        builds["hw_crc"] = replay(frames, config, raw_key, True, "block", build_root)
    nohook = replay(frames, config, raw_key, unit_available, "off", build_root)
    out["replay_reproduces_run"] = all(b["torques"] == nohook["torques"] for b in builds.values())
    for name, build in builds.items():
        for key in ("isr_cycles_max", "isr_cycles_p99", "isr_instructions_max", "control_isr_cycles_max"):
            out[f"{name}_{key}"] = build["budgets"][key]
    out["host_us_per_isr_p99_nohook"] = nohook["budgets"]["host_us_per_isr_p99"]
    out["host_us_per_sample_p99_nohook"] = nohook["budgets"]["host_us_per_sample_p99"]
    out["goals"] = {k: {"goal": goal, "measured": out.get(k), "met": out.get(k) is not None and out[k] <= goal}
                    for k, goal in GOALS.items()}
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=10.0, help="simulated seconds of the lock-step pil run")
    parser.add_argument("--steps", type=int, default=300, help="learning steps of the emulator-speed comparison")
    parser.add_argument("--no-qemu", action="store_true", help="skip the QEMU comparison")
    parser.add_argument("--json", action="store_true", help="one JSON object (benchmarks/results/bench_pil.json)")
    args = parser.parse_args()
    result: dict[str, object] = {"clock_hz": CLOCK_HZ, "load_average_start": list(os.getloadavg())}
    with tempfile.TemporaryDirectory(prefix="bench-pil-") as tmp_name:
        tmp = Path(tmp_name)
        build_root = tmp / "build"
        result["emulator"] = emulator_speed(ControllerConfig(), args.steps, build_root)
        if not args.no_qemu:
            result["emulator"] |= qemu_speed(tmp / "qemu")
        if image_target_available():
            result |= image_budgets(args.duration_s, build_root, tmp)
        else:
            result["image"] = "not built: firmware_model/c has no `make image` target in this revision"
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_pil.json
        publish("bench_pil", result, indent=2)
    else:
        print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
