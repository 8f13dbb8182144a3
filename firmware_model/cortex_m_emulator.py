"""The C firmware cross-compiled for Cortex-M4 / M0+ and run in an emulator, to measure its cost.

``build_elf`` compiles the real controller sources of a bundle (``c_bundle.write_generated``:
``flexctl.c``, ``fixed.c``, ``tables.c``, the generated ``flexctl_tables.c`` and
``flexctl_params.h``) with ``arm-none-eabi-gcc -mcpu=<cpu> -mthumb -O2`` plus a tiny harness
(``HARNESS_C``: the generated parameters and initial weights as ``const`` objects, one
``flexctl_t`` in RAM, entry points for init and the golden ops) and links them with
``LINKER_SCRIPT``: code and ``const`` data at ``FLASH_BASE``, RAM at ``RAM_BASE``, no libc,
libgcc for the helpers the compiler calls (M0+: ``__aeabi_lmul``, ``__aeabi_idivmod``).

``CortexMController`` loads that ELF into unicorn (ARM, Thumb, M-class) and behaves like
``FixedController`` for the golden replay (``step``, the mode commands, ``weight_crc32``,
``telemetry``, ``master_weights``): ``step`` writes the measurement into RAM and calls
``flexctl_step`` itself (r0..r2 = ctl, measurement, command; lr = a halt address), so a
profile holds exactly the instructions of ``flexctl_step`` and its callees, like callgrind's
``--toggle-collect=flexctl_step``.

While ``profile`` is on, a basic-block hook records every executed block; each block's
instructions are disassembled once with capstone and costed with the timing model of the CPU
(``M4_TIMING`` / ``M0PLUS_TIMING``, printed by ``timing_table``): branch taken or not is read
from the next executed block. The model assumes zero-wait-state memory (code and tables in
SRAM / CCM-SRAM, or flash behind an accelerator that never misses): a cycle *model* of the
executed instruction stream, not a cycle-accurate simulation of a particular MCU.

The image also holds ``flexlink_secoc.c``: ``secoc_init`` expands a key, ``secoc_verify`` and
``secoc_mac`` call ``flexlink_secoc_verify`` / ``flexlink_secoc_mac`` directly (arguments 5.. on the
stack), profiled like ``step``; ``profile_secoc`` runs them on ``SecocVector`` s (the caller's golden
frames with their Python MACs) and fails unless every emulated MAC equals the Python one.

``hw_crc=True`` builds the harness's ``flexctl_hal_crc32`` instead of the software default: it
feeds an STM32-style CRC unit that the emulator models at ``CRC_UNIT_BASE`` (same CRC-32), each
word costing the unit's ``CRC_UNIT_CYCLES_PER_WORD`` bus cycles ("CRC unit wait" in the profile).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
import subprocess
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from firmware_model.c_bundle import C_DIR, write_generated
from firmware_model.c_golden import GoldenOp
from firmware_model.c_params import config_to_dict
from firmware_model.config import ControllerConfig
from firmware_model.fixed_controller import COLUMNS
from firmware_model.interface import Command, ControllerState, Measurement

ARM_GCC = "arm-none-eabi-gcc"
CPUS = ("cortex-m4", "cortex-m0plus")
FLASH_BASE = 0x0800_0000
FLASH_SIZE = 0x0008_0000
RAM_BASE = 0x2000_0000
RAM_SIZE = 0x0002_0000
CORE_SOURCES = ("flexctl.c", "flexctl_crc.c", "fixed.c", "tables.c", "flexctl_tables.c", "flexlink_secoc.c")
CFLAGS = (
    "-std=c99", "-O2", "-mthumb", "-mfloat-abi=soft", "-ffreestanding", "-ffunction-sections", "-fdata-sections",
    "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion", "-Wno-sign-conversion",
)

LINKER_SCRIPT = f"""\
/* cortex_m_emulator.py: code and const data in flash, everything else in RAM (no startup
 * code: the emulator loads .data at its RAM address and the RAM starts zeroed). */
MEMORY
{{
    FLASH (rx) : ORIGIN = 0x{FLASH_BASE:08X}, LENGTH = 0x{FLASH_SIZE:X}
    RAM (rwx)  : ORIGIN = 0x{RAM_BASE:08X}, LENGTH = 0x{RAM_SIZE:X}
}}
ENTRY(emu_init)
SECTIONS
{{
    .text : {{ *(.text*) *(.rodata*) }} > FLASH
    .data : {{ *(.data*) }} > RAM
    .bss (NOLOAD) : {{ *(.bss*) *(COMMON) }} > RAM
    /DISCARD/ : {{ *(.ARM.exidx*) *(.comment) }}
}}
"""

HARNESS_C = """\
/* emu_harness.c - cortex_m_emulator.py: the controller as a bare-metal image for the emulator. */
#include <stddef.h>

#include "flexctl.h"
#include "flexctl_crc.h"
#include "flexctl_params.h"
#include "flexlink_secoc.h"

static const flexctl_params_t emu_params = FLEXCTL_PARAMS_INIT;
const flexctl_weights_t emu_initial_weights = FLEXCTL_WEIGHTS_INIT;
flexctl_t emu_ctl;
flexctl_measurement_t emu_measurement;
flexctl_command_t emu_command;
flexctl_status_t emu_status;
flexctl_weights_t emu_weights;
volatile int32_t emu_result;
/* SecOC: the emulator writes the raw key and the secured frames, then calls emu_secoc_init and
 * flexlink_secoc_verify / flexlink_secoc_mac itself (arguments 5.. on the stack). */
uint8_t emu_secoc_raw[FLEXLINK_SECOC_KEY_BYTES];
uint8_t emu_secoc_frames[8u * FLEXLINK_SECOC_MAX_FRAMES];
flexlink_secoc_key_t emu_secoc_key;
flexlink_secoc_freshness_t emu_secoc_freshness;
/* Layout facts the emulator reads from the ELF. */
const uint32_t emu_layout[6] = {
    (uint32_t)offsetof(flexctl_t, weight_crc32), (uint32_t)sizeof(flexctl_t),
    (uint32_t)offsetof(flexctl_t, master), (uint32_t)sizeof(flexctl_status_t),
    (uint32_t)offsetof(flexctl_t, w_hidden_qw), (uint32_t)offsetof(flexctl_t, w_output_qw)};

/* The emulator stops when the return address reaches here. */
void emu_halt(void)
{
    for (;;) {
    }
}

void emu_init(void)
{
    emu_result = flexctl_init(&emu_ctl, &emu_params, &emu_initial_weights);
}

void emu_secoc_init(void)
{
    flexlink_secoc_init(&emu_secoc_key, emu_secoc_raw);
    emu_secoc_freshness.have_last = 0u;
    emu_secoc_freshness.last_fv = 0u;
}

void emu_step(void)
{
    flexctl_step(&emu_ctl, &emu_measurement, &emu_command);
}

/* The golden ops (c_golden.GoldenOp, golden_runner.c apply_op). */
void emu_op(int32_t op)
{
    switch (op) {
    case 1: flexctl_arm(&emu_ctl); break;
    case 2: flexctl_enable(&emu_ctl); break;
    case 3: flexctl_disable(&emu_ctl); break;
    case 4: flexctl_reset(&emu_ctl); break;
    case 5: flexctl_sensor_timeout(&emu_ctl); break;
    case 6: flexctl_set_learning(&emu_ctl, 1); break;
    case 7: flexctl_set_learning(&emu_ctl, 0); break;
    case 8: emu_ctl.master.hidden_qm[0] ^= 1; break;
    case 9: emu_result = flexctl_restore_weights(&emu_ctl, &emu_initial_weights); break;
    default: break;
    }
}

/* Flip bit `bit` of byte `offset` of the weight image (fault injection for the tests). */
void emu_flip(uint32_t offset, uint32_t bit)
{
    ((volatile uint8_t *)&emu_ctl)[offset] ^= (uint8_t)(1u << bit);
}

void emu_read(void)
{
    flexctl_get_status(&emu_ctl, &emu_status);
    flexctl_save_weights(&emu_ctl, &emu_weights);
}

#ifdef EMU_HW_CRC
/* flexctl_hal_crc32 on a CRC peripheral the emulator models at 0x40023000 (STM32 register
 * layout: DR, CR bit 0 RESET loads INIT), configured zlib-compatible (REV_IN = word, REV_OUT),
 * so DR reads the reflected CRC register; on a real STM32, INIT takes __RBIT(crc). */
#define EMU_CRC_DR (*(volatile uint32_t *)0x40023000u)
#define EMU_CRC_CR (*(volatile uint32_t *)0x40023008u)
#define EMU_CRC_INIT (*(volatile uint32_t *)0x40023010u)
uint32_t flexctl_hal_crc32(uint32_t crc, const uint32_t *data, uint32_t words)
{
    const uint32_t *end = data + words;
    const uint32_t *quads_end = data + (words & ~3u);
    EMU_CRC_INIT = crc;
    EMU_CRC_CR = 1u;
    while (data != quads_end) { /* unrolled: the unit's 4 cycles per word, not the loop, set the pace */
        EMU_CRC_DR = data[0];
        EMU_CRC_DR = data[1];
        EMU_CRC_DR = data[2];
        EMU_CRC_DR = data[3];
        data += 4;
    }
    while (data != end) {
        EMU_CRC_DR = *data++;
    }
    return EMU_CRC_DR;
}
#endif

/* No libc: the struct copies GCC may turn into calls. */
void *memcpy(void *dst, const void *src, size_t n)
{
    volatile uint8_t *d = dst;
    const volatile uint8_t *s = src;
    while (n--) {
        *d++ = *s++;
    }
    return dst;
}

void *memset(void *dst, int c, size_t n)
{
    volatile uint8_t *d = dst;
    while (n--) {
        *d++ = (uint8_t)c;
    }
    return dst;
}
"""

_ENTRY_POINTS = ("emu_init", "emu_step", "emu_op", "emu_flip", "emu_read", "emu_halt", "flexctl_step", "emu_layout",
                 "emu_ctl", "emu_measurement", "emu_command", "emu_status", "emu_weights", "emu_result",
                 "emu_secoc_init", "emu_secoc_raw", "emu_secoc_frames", "emu_secoc_key", "emu_secoc_freshness",
                 "flexlink_secoc_verify", "flexlink_secoc_mac")


_STATUS = struct.Struct("<4B6I8ih2x")  # flexctl_status_t under the AAPCS
_CRC_TABLE: list[int] = []


def arm_gcc_available() -> bool:
    """True when ``arm-none-eabi-gcc`` is on PATH."""
    return shutil.which(ARM_GCC) is not None


HW_CRC_FLAGS = ("-DFLEXCTL_HAL_CRC32_EXTERNAL", "-DEMU_HW_CRC")
"""Build the harness's peripheral flexctl_hal_crc32 instead of the software default."""
CRC_UNIT_BASE = 0x4002_3000
CRC_UNIT_CYCLES_PER_WORD = 4
"""STM32 CRC unit: one 32-bit word per 4 AHB cycles; a DR write waits for the previous word."""


def build_elf(config: ControllerConfig, cpu: str, build_root: str | Path, extra_cflags: Iterable[str] = (),
              hw_crc: bool = False) -> Path:
    """Cross-compile the controller + harness for ``cpu`` and link the ELF (cached by inputs);
    ``hw_crc``: the weight CRC on the emulated CRC unit (``HW_CRC_FLAGS``)."""
    if cpu not in CPUS:
        raise ValueError(f"cpu must be one of {CPUS}")
    extra = tuple(extra_cflags) + (HW_CRC_FLAGS if hw_crc else ())
    key = hashlib.sha256()
    for src in sorted(C_DIR.iterdir()):
        if src.is_file():
            key.update(src.name.encode() + src.read_bytes())
    version = subprocess.run([ARM_GCC, "--version"], capture_output=True, text=True, check=True).stdout
    key.update(json.dumps(config_to_dict(config), sort_keys=True).encode())
    key.update((HARNESS_C + LINKER_SCRIPT + cpu + " ".join(CFLAGS + extra + _ENTRY_POINTS) + version).encode())
    out = Path(build_root) / f"emu-{cpu}-{key.hexdigest()[:16]}"
    elf = out / "flexctl.elf"
    if elf.exists():
        return elf
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    write_generated(tmp, config, None, None)
    (tmp / "emu_harness.c").write_text(HARNESS_C)
    (tmp / "emu.ld").write_text(LINKER_SCRIPT)
    flags = [*CFLAGS, f"-mcpu={cpu}", f"-DFLEXCTL_MAX_HIDDEN={config.hidden_units}", *extra]
    objects = []
    for src in (*CORE_SOURCES, "emu_harness.c"):
        obj = src.replace(".c", ".o")
        more = ["-fno-tree-loop-distribute-patterns"] if src == "emu_harness.c" else []
        _run([ARM_GCC, *flags, *more, "-c", "-o", obj, src], tmp)
        objects.append(obj)
    keep = [f"-Wl,--undefined={name}" for name in _ENTRY_POINTS]
    _run([ARM_GCC, f"-mcpu={cpu}", "-mthumb", "-mfloat-abi=soft", "-nostdlib", "-nostartfiles", "-T", "emu.ld",
          "-Wl,--gc-sections", *keep, "-o", "flexctl.elf", *objects, "-lgcc"], tmp)
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return elf


def _run(cmd: list[str], cwd: Path) -> None:
    result = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed in {cwd}:\n{result.stdout}\n{result.stderr}")


# -- timing models ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Timing:
    """Cycles per instruction class of one core (zero-wait-state memory).

    ``branch_refill`` is P, the pipeline refill after a taken branch; a taken branch costs
    1 + P, a not taken one 1 (M0+ has no P: its taken branches have fixed costs).
    """

    name: str
    rows: tuple[tuple[str, str, str], ...]  # (class, instructions, cycles) for the printed table
    alu: int
    mul: int
    mla: int
    mull: int
    div: int
    load: int
    load_pipelined: int
    store: int
    double: int            # LDRD / STRD
    multiple_base: int     # LDM/STM/PUSH/POP: base + N
    branch_refill: int     # P
    pc_load_extra: int     # POP/LDM with PC: base + N + this
    bl: int
    bx: int
    b_taken: int
    it: int


M4_TIMING = Timing(
    name="Cortex-M4 (ARM DDI 0439 table 3-1), zero wait states",
    rows=(
        ("ALU", "MOV ADD SUB AND ORR EOR BIC LSL ASR CMP TST UXT SXT UBFX BFI CLZ ...", "1"),
        ("MUL", "MUL(S)", "1"),
        ("MLA", "MLA MLS", "2"),
        ("long multiply", "SMULL UMULL SMLAL UMLAL (and SMLAL<xy>)", "1"),
        ("divide", "SDIV UDIV (2..12, early termination)", "12 (assumed worst case)"),
        ("load", "LDR LDRB LDRH LDRSB LDRSH", "2"),
        ("load pipelined", "a load right after a load, address not using that load's result", "1"),
        ("store", "STR STRB STRH (write buffer)", "1"),
        ("address stall", "a load/store addressed by the result of the instruction right before it", "+1"),
        ("double", "LDRD STRD", "3 (1+N, N=2)"),
        ("multiple", "LDM STM PUSH POP", "1+N"),
        ("return", "POP/LDM with PC", "1+N+P"),
        ("branch taken", "B Bcc CBZ CBNZ taken", "1+P, P=2"),
        ("branch not taken", "Bcc CBZ CBNZ not taken, failed IT conditions", "1"),
        ("call/return", "BL, BX, BLX", "1+P = 3"),
        ("IT", "IT (not folded)", "1"),
    ),
    alu=1, mul=1, mla=2, mull=1, div=12, load=2, load_pipelined=1, store=1, double=3, multiple_base=1,
    branch_refill=2, pc_load_extra=2, bl=3, bx=3, b_taken=3, it=1,
)

M0PLUS_TIMING = Timing(
    name="Cortex-M0+ (ARM DDI 0484 table 3-1, single-cycle multiplier), zero wait states",
    rows=(
        ("ALU", "MOVS ADDS SUBS ANDS ORRS EORS LSLS ASRS CMP UXTB SXTH ...", "1"),
        ("MUL", "MULS (32 x 32 -> 32 only; 64-bit products call __aeabi_lmul)", "1"),
        ("divide", "none: __aeabi_idivmod (executed and counted)", "-"),
        ("load", "LDR LDRB LDRH LDRSB LDRSH (no pipelining)", "2"),
        ("store", "STR STRB STRH", "2"),
        ("multiple", "LDM STM PUSH POP", "1+N"),
        ("return", "POP with PC", "3+N"),
        ("branch taken", "B Bcc taken", "2"),
        ("branch not taken", "Bcc not taken", "1"),
        ("call", "BL", "3"),
        ("BX/BLX", "BX BLX", "2"),
    ),
    alu=1, mul=1, mla=1, mull=1, div=1, load=2, load_pipelined=2, store=2, double=3, multiple_base=1,
    branch_refill=1, pc_load_extra=2, bl=3, bx=2, b_taken=2, it=1,
)

TIMINGS = {"cortex-m4": M4_TIMING, "cortex-m0plus": M0PLUS_TIMING}


def timing_table(cpu: str) -> str:
    """The timing model of ``cpu`` as a Markdown table."""
    t = TIMINGS[cpu]
    lines = [f"{t.name}:", "", "| class | instructions | cycles |", "|---|---|---|"]
    lines += [f"| {c} | {i} | {n} |" for c, i, n in t.rows]
    return "\n".join(lines)


@dataclass(frozen=True)
class _Insn:
    address: int
    size: int
    text: str
    cls: str               # timing class (the key of Profile.classes)
    cycles: int            # cost when it falls through (not taken / executed)
    taken_cycles: int      # cost when control leaves the block through it (0: not a branch)
    function: str
    conditional: bool      # has a condition (Bcc, or inside an IT block)


@dataclass
class Profile:
    """Executed instructions and modelled cycles (inclusive of callees) over some calls."""

    cpu: str
    calls: int = 0
    instructions: int = 0
    cycles: int = 0
    per_call_instructions: list[int] = field(default_factory=list)
    per_call_cycles: list[int] = field(default_factory=list)
    functions: Counter = field(default_factory=Counter)       # self instructions per function
    function_cycles: Counter = field(default_factory=Counter)
    classes: Counter = field(default_factory=Counter)         # instructions per timing class
    class_cycles: Counter = field(default_factory=Counter)
    refills: int = 0  # taken branches, calls and returns: each costs P (M4: P = 2 modelled)

    def per_call(self) -> tuple[float, float]:
        """Mean (instructions, cycles) per profiled call."""
        return self.instructions / max(self.calls, 1), self.cycles / max(self.calls, 1)

    def report(self, top: int = 12) -> str:
        """A text profile: per-function self instructions and cycles, per-class mix."""
        ins, cyc = self.per_call()
        lines = [f"{self.cpu}: {self.calls} calls, {ins:.1f} instructions and {cyc:.1f} cycles per call "
                 f"(CPI {cyc / max(ins, 1):.2f})", "  function                        instr/call  cycles/call    %"]
        for name, n in self.function_cycles.most_common(top):
            lines.append(f"  {name:30s} {self.functions[name] / self.calls:11.1f} {n / self.calls:12.1f} "
                         f"{100 * n / max(self.cycles, 1):5.1f}")
        lines.append("  class                           instr/call  cycles/call")
        for name, n in self.classes.most_common():
            lines.append(f"  {name:30s} {n / self.calls:11.1f} {self.class_cycles[name] / self.calls:12.1f}")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, object]:
        ins, cyc = self.per_call()
        return {
            "calls": self.calls,
            "instructions_per_call": ins,
            "cycles_per_call": cyc,
            "max_cycles": max(self.per_call_cycles, default=0),
            "refills_per_call": self.refills / max(self.calls, 1),
            "functions": {k: {"instructions": self.functions[k] / self.calls, "cycles": v / self.calls}
                          for k, v in self.function_cycles.most_common()},
            "classes": {k: {"instructions": v / self.calls, "cycles": self.class_cycles[k] / self.calls}
                        for k, v in self.classes.most_common()},
        }


def _classify(insn, timing: Timing, cs_arm) -> tuple[str, int, int]:
    """(class, fall-through cycles, taken cycles) of one capstone instruction."""
    a = cs_arm
    i = insn.id
    ops = insn.operands
    regs = [op.reg for op in ops if op.type == a.ARM_OP_REG]
    writes_pc = a.ARM_REG_PC in regs
    t = timing
    if i in (a.ARM_INS_LDR, a.ARM_INS_LDRB, a.ARM_INS_LDRH, a.ARM_INS_LDRSB, a.ARM_INS_LDRSH):
        if ops and ops[0].type == a.ARM_OP_REG and ops[0].reg == a.ARM_REG_PC:
            return "return", t.load, t.load + t.branch_refill
        return "load", t.load, 0
    if i in (a.ARM_INS_STR, a.ARM_INS_STRB, a.ARM_INS_STRH):
        return "store", t.store, 0
    if i in (a.ARM_INS_LDRD, a.ARM_INS_STRD):
        return "double", t.double, 0
    if i in (a.ARM_INS_PUSH, a.ARM_INS_POP, a.ARM_INS_LDM, a.ARM_INS_LDMDB, a.ARM_INS_STM, a.ARM_INS_STMDB):
        n = len([op for op in ops if op.type == a.ARM_OP_REG])
        if i not in (a.ARM_INS_PUSH, a.ARM_INS_POP):
            n -= 1  # the base register
        if writes_pc and i in (a.ARM_INS_POP, a.ARM_INS_LDM):
            # a failed IT condition falls through in 1 cycle
            return "return", 1, t.multiple_base + n + t.pc_load_extra
        return "multiple", t.multiple_base + n, 0
    if i == a.ARM_INS_BL:
        return "call/return", t.bl, t.bl
    if i in (a.ARM_INS_BX, a.ARM_INS_BLX):
        return "call/return", 1, t.bx
    if i in (a.ARM_INS_B, a.ARM_INS_CBZ, a.ARM_INS_CBNZ):
        return "branch", 1, t.b_taken
    if i in (a.ARM_INS_TBB, a.ARM_INS_TBH):
        return "branch", 2 + t.branch_refill, 2 + t.branch_refill
    if i in (a.ARM_INS_MOV, a.ARM_INS_ADD) and ops and ops[0].type == a.ARM_OP_REG and ops[0].reg == a.ARM_REG_PC:
        return "branch", 1, 1 + t.branch_refill
    if i == a.ARM_INS_MUL:
        return "mul", t.mul, 0
    if i in (a.ARM_INS_MLA, a.ARM_INS_MLS):
        return "mla", t.mla, 0
    if i in (a.ARM_INS_SMULL, a.ARM_INS_UMULL, a.ARM_INS_SMLAL, a.ARM_INS_UMLAL, a.ARM_INS_SMLALBB,
             a.ARM_INS_SMLALBT, a.ARM_INS_SMLALTB, a.ARM_INS_SMLALTT, a.ARM_INS_UMAAL):
        return "long multiply", t.mull, 0
    if i in (a.ARM_INS_SDIV, a.ARM_INS_UDIV):
        return "divide", t.div, 0
    if i == a.ARM_INS_IT:
        return "IT", t.it, 0
    return "ALU", t.alu, 0


class CortexMController:
    """The cross-compiled controller in unicorn (see module docstring); ``FixedController``-like."""

    def __init__(self, config: ControllerConfig, cpu: str = "cortex-m4", elf: str | Path | None = None,
                 build_root: str | Path | None = None, hw_crc: bool = False) -> None:
        import capstone
        import capstone.arm as cs_arm
        import unicorn
        from elftools.elf.elffile import ELFFile
        from elftools.elf.sections import SymbolTableSection

        self.config = config
        self.cpu = cpu
        self.timing = TIMINGS[cpu]
        if elf is None:
            if build_root is None:
                import tempfile

                build_root = Path(tempfile.gettempdir()) / "flexlink-emu"
            elf = build_elf(config, cpu, build_root, hw_crc=hw_crc)
        self.hw_crc = hw_crc
        self.elf_path = Path(elf)
        self._uc_mod = unicorn
        self._cs_arm = cs_arm
        self.symbols: dict[str, tuple[int, int]] = {}
        functions: list[tuple[int, int, str]] = []
        segments: list[tuple[int, bytes]] = []
        with open(self.elf_path, "rb") as f:
            elf_file = ELFFile(f)
            for section in elf_file.iter_sections():
                if section["sh_flags"] & 0x2 and section["sh_type"] != "SHT_NOBITS" and section["sh_size"]:
                    segments.append((section["sh_addr"], section.data()))
                if isinstance(section, SymbolTableSection):
                    for sym in section.iter_symbols():
                        if sym.name and sym["st_info"]["type"] in ("STT_FUNC", "STT_OBJECT"):
                            addr = sym["st_value"] & ~1 if sym["st_info"]["type"] == "STT_FUNC" else sym["st_value"]
                            self.symbols[sym.name] = (addr, sym["st_size"])
                            if sym["st_info"]["type"] == "STT_FUNC":
                                functions.append((addr, sym["st_size"], sym.name))
        functions.sort()
        self._functions = functions
        self._code = {addr: data for addr, data in segments}
        uc = unicorn.Uc(unicorn.UC_ARCH_ARM, unicorn.UC_MODE_THUMB | unicorn.UC_MODE_MCLASS)
        uc.ctl_set_cpu_model(unicorn.arm_const.UC_CPU_ARM_CORTEX_M0 if cpu == "cortex-m0plus"
                             else unicorn.arm_const.UC_CPU_ARM_CORTEX_M4)
        uc.mem_map(FLASH_BASE, FLASH_SIZE)
        uc.mem_map(RAM_BASE, RAM_SIZE)
        for addr, data in segments:
            uc.mem_write(addr, data)
        self._crc_unit = [0xFFFFFFFF, 0xFFFFFFFF]  # INIT, the (reflected) CRC register
        uc.mmio_map(CRC_UNIT_BASE, 0x1000, self._crc_read, None, self._crc_write, None)
        self._uc = uc
        self._cs = capstone.Cs(capstone.CS_ARCH_ARM, capstone.CS_MODE_THUMB | capstone.CS_MODE_MCLASS)
        self._cs.detail = True
        self._blocks: dict[tuple[int, int], list[_Insn]] = {}
        self._it_open: dict[int, int] = {}  # block start -> instructions of an IT block still to come
        self._profile: Profile | None = None
        self._trace: list[tuple[int, int]] = []
        self._crc_words = 0
        self._hook = None
        layout = self._read(self.symbols["emu_layout"][0], 24)
        (self._crc_offset, self._ctl_size, self._master_offset, status_size, self._w_hidden_offset,
         self._w_output_offset) = struct.unpack("<6I", layout)
        self._ctl = self.symbols["emu_ctl"][0]
        self._call("emu_init")
        if self._i32("emu_result") != 0:
            raise RuntimeError(f"flexctl_init failed in the emulator ({self._i32('emu_result')})")
        if status_size != _STATUS.size:
            raise RuntimeError(f"flexctl_status_t is {status_size} bytes on {cpu}; the emulator expects {_STATUS.size}")

    # -- memory and calls --------------------------------------------------------------------
    def _read(self, addr: int, size: int) -> bytes:
        return bytes(self._uc.mem_read(addr, size))

    def _i32(self, name: str) -> int:
        return struct.unpack("<i", self._read(self.symbols[name][0], 4))[0]

    def _call(self, name: str, *args: int) -> None:
        """Call ``name`` under the AAPCS: 32-bit words ``args`` in r0..r3, the rest on the stack (at most 4)."""
        uc = self._uc
        a = self._uc_mod.arm_const
        if len(args) > 8:
            raise ValueError("at most 8 argument words")
        for reg, value in zip((a.UC_ARM_REG_R0, a.UC_ARM_REG_R1, a.UC_ARM_REG_R2, a.UC_ARM_REG_R3), args):
            uc.reg_write(reg, value & 0xFFFFFFFF)
        halt = self.symbols["emu_halt"][0]
        sp = RAM_BASE + RAM_SIZE - 16
        if len(args) > 4:
            uc.mem_write(sp, struct.pack(f"<{len(args) - 4}I", *(v & 0xFFFFFFFF for v in args[4:])))
        uc.reg_write(a.UC_ARM_REG_SP, sp)
        uc.reg_write(a.UC_ARM_REG_LR, halt | 1)
        start = self.symbols[name][0]
        uc.emu_start(start | 1, halt, count=50_000_000)
        pc = uc.reg_read(a.UC_ARM_REG_PC)
        if pc != halt:
            raise RuntimeError(f"{name} did not return (pc 0x{pc:08X})")

    # -- profiling ---------------------------------------------------------------------------
    def _function_of(self, addr: int) -> str:
        lo, hi = 0, len(self._functions)
        while lo < hi:
            mid = (lo + hi) // 2
            if self._functions[mid][0] <= addr:
                lo = mid + 1
            else:
                hi = mid
        if lo:
            start, size, name = self._functions[lo - 1]
            if start <= addr < start + max(size, 2):
                return name
        return f"0x{addr:08X}"

    def _block(self, addr: int, size: int) -> list[_Insn]:
        key = (addr, size)
        insns = self._blocks.get(key)
        if insns is None:
            code = self._read(addr, size)
            insns = []
            prev = None
            # unicorn may end a block right after an IT: the block that follows starts inside the IT
            # block, where capstone, decoding it alone, cannot see the condition
            it_left = self._it_open.pop(addr, 0)
            for ci in self._cs.disasm(code, addr):
                cls, cycles, taken = _classify(ci, self.timing, self._cs_arm)
                if cls == "load" and prev is not None and self._pipelines(prev, ci):
                    cls, cycles = "load pipelined", self.timing.load_pipelined
                elif cls in ("load", "store", "double") and prev is not None and self._address_stall(prev, ci):
                    cls, cycles = cls + " (address stall)", cycles + 1
                cond = it_left > 0 or ci.cc not in (self._cs_arm.ARM_CC_AL, self._cs_arm.ARM_CC_INVALID)
                it_left = len(ci.mnemonic) - 1 if ci.id == self._cs_arm.ARM_INS_IT else max(it_left - 1, 0)
                insns.append(_Insn(ci.address, ci.size, f"{ci.mnemonic} {ci.op_str}", cls, cycles, taken,
                                   self._function_of(ci.address), cond))
                prev = ci
            if it_left:
                self._it_open[addr + size] = it_left
            if sum(i.size for i in insns) != size:
                raise RuntimeError(f"capstone decoded {sum(i.size for i in insns)} of {size} bytes at 0x{addr:08X}")
            self._blocks[key] = insns
        return insns

    def _pipelines(self, prev, cur) -> bool:
        """Cortex-M4: a load right after a single load whose result it does not address with."""
        a = self._cs_arm
        if self.cpu != "cortex-m4":
            return False
        if prev.id not in (a.ARM_INS_LDR, a.ARM_INS_LDRB, a.ARM_INS_LDRH, a.ARM_INS_LDRSB, a.ARM_INS_LDRSH):
            return False
        if prev.operands[0].type != a.ARM_OP_REG or prev.operands[0].reg == a.ARM_REG_PC:
            return False
        dest = prev.operands[0].reg
        for op in cur.operands:
            if op.type == a.ARM_OP_MEM and dest in (op.mem.base, op.mem.index):
                return False
        return True

    def executed(self, trace: list[tuple[int, int]] | None = None) -> Counter:
        """Executions per instruction address of the last profiled step (or of ``trace``)."""
        counts: Counter = Counter()
        for addr, size in self._trace if trace is None else trace:
            for insn in self._block(addr, size):
                counts[insn.address] += 1
        return counts

    def instruction(self, address: int) -> _Insn:
        """The decoded instruction at ``address`` (of a block already executed while profiling)."""
        for insns in self._blocks.values():
            for insn in insns:
                if insn.address == address:
                    return insn
        raise KeyError(hex(address))

    def _crc_read(self, uc, offset, size, user_data) -> int:
        return self._crc_unit[1] if offset == 0 else self._crc_unit[0] if offset == 0x10 else 0

    def _crc_write(self, uc, offset, size, value, user_data) -> None:
        from firmware_model.tables import Crc32

        if offset == 0x10:
            self._crc_unit[0] = value
        elif offset == 0x8 and value & 1:
            self._crc_unit[1] = self._crc_unit[0]
        elif offset == 0:
            crc = self._crc_unit[1]
            table = _CRC_TABLE or _CRC_TABLE.extend(Crc32().table) or _CRC_TABLE
            crc ^= value
            for _ in range(4):
                crc = table[crc & 0xFF] ^ (crc >> 8)
            self._crc_unit[1] = crc
            if self._profile is not None:
                self._crc_words += 1

    def _address_stall(self, prev, cur) -> bool:
        """Cortex-M4: a load/store whose address uses the result of the data-processing
        instruction right before it waits one cycle (no forwarding path to the AGU)."""
        a = self._cs_arm
        if self.cpu != "cortex-m4" or _classify(prev, self.timing, a)[0] not in ("ALU", "mul", "mla", "long multiply"):
            return False
        if prev.id == a.ARM_INS_IT:
            return False
        written = set(prev.regs_access()[1])
        for op in cur.operands:
            if op.type == a.ARM_OP_MEM and written & {op.mem.base, op.mem.index}:
                return True
        return False

    def _on_block(self, uc, address, size, user_data) -> None:
        self._trace.append((address, size))

    def _account(self, profile: Profile, trace: list[tuple[int, int]], end: int) -> None:
        ins = cyc = refills = 0
        for k, (addr, size) in enumerate(trace):
            block = self._block(addr, size)
            nxt = trace[k + 1][0] if k + 1 < len(trace) else end
            last = len(block) - 1
            for n, insn in enumerate(block):
                c = insn.cycles
                cls = insn.cls
                if n == last and insn.taken_cycles and nxt != addr + size:
                    c = insn.taken_cycles
                    refills += 1
                    if cls == "branch":
                        cls = "branch taken"
                elif cls == "branch":
                    cls = "branch not taken"
                profile.functions[insn.function] += 1
                profile.function_cycles[insn.function] += c
                profile.classes[cls] += 1
                profile.class_cycles[cls] += c
                cyc += c
            ins += len(block)
        profile.calls += 1
        profile.refills += refills
        profile.instructions += ins
        profile.cycles += cyc
        profile.per_call_instructions.append(ins)
        profile.per_call_cycles.append(cyc)

    def start_profile(self) -> Profile:
        """Profile every following ``step`` (flexctl_step inclusive), ``secoc_mac`` and ``secoc_verify``
        until ``stop_profile``."""
        self._profile = Profile(self.cpu)
        if self._hook is None:
            self._hook = self._uc.hook_add(self._uc_mod.UC_HOOK_BLOCK, self._on_block)
            self._uc.ctl_flush_tb()  # blocks translated before the hook do not call it
        return self._profile

    def stop_profile(self) -> Profile:
        profile = self._profile
        if self._hook is not None:
            self._uc.hook_del(self._hook)
            self._uc.ctl_flush_tb()
            self._hook = None
        self._profile = None
        return profile

    # -- the Controller-like surface ----------------------------------------------------------
    def step(self, measurement: Measurement) -> Command:
        """One ``flexctl_step`` on ``measurement`` (profiled while a profile is on)."""
        adc = list(measurement.strain_adc) + [0] * (4 - len(measurement.strain_adc))
        truth = measurement.tip_truth_counts if measurement.tip_truth_counts is not None else 0
        m_addr = self.symbols["emu_measurement"][0]
        c_addr = self.symbols["emu_command"][0]
        self._uc.mem_write(m_addr, struct.pack("<iii4h", measurement.encoder_counts, measurement.setpoint_counts,
                                               truth, *adc))
        self._profiled_call("flexctl_step", self._ctl, m_addr, c_addr)
        torque, state = struct.unpack("<hB", self._read(c_addr, 3))
        return Command(torque, ControllerState(state))

    def _profiled_call(self, name: str, *args: int) -> None:
        """``_call``, accounted in the current profile (if any) as one call of ``name``."""
        self._trace = []
        self._crc_words = 0
        self._call(name, *args)
        if self._profile is not None:
            self._account(self._profile, self._trace, self.symbols["emu_halt"][0])
            if self._crc_words:
                # the store to DR is costed as 1 cycle; the unit holds the bus for the rest
                stall = self._crc_words * (CRC_UNIT_CYCLES_PER_WORD - 1)
                self._profile.classes["CRC unit wait"] += 0
                self._profile.class_cycles["CRC unit wait"] += stall
                self._profile.function_cycles["flexctl_hal_crc32"] += stall
                self._profile.cycles += stall
                self._profile.per_call_cycles[-1] += stall

    # -- SecOC (flexlink_secoc.c) --------------------------------------------------------------
    def secoc_init(self, raw_key: bytes) -> None:
        """Expand the 16-byte AES-128 key (``flexlink_secoc_init``) and clear the freshness state."""
        if len(raw_key) != 16:
            raise ValueError("the key is 16 bytes")
        self._uc.mem_write(self.symbols["emu_secoc_raw"][0], raw_key)
        self._call("emu_secoc_init")

    def _secoc_frames(self, frames: bytes) -> int:
        if len(frames) not in (8, 16):
            raise ValueError("one or two 8-byte frames")
        self._uc.mem_write(self.symbols["emu_secoc_frames"][0], frames)
        return len(frames) // 8

    def secoc_mac(self, data_id: int, frames: bytes, fv: int) -> int:
        """``flexlink_secoc_mac``: the 32-bit truncated CMAC of ``frames`` (8 or 16 bytes) under CAN id
        ``data_id`` and freshness value ``fv`` (profiled while a profile is on)."""
        n = self._secoc_frames(frames)
        # uint64 fv: the 5th argument, 8-byte aligned on the stack (low word first)
        self._profiled_call("flexlink_secoc_mac", self.symbols["emu_secoc_key"][0], data_id,
                            self.symbols["emu_secoc_frames"][0], n, fv & 0xFFFFFFFF, fv >> 32)
        return self._uc.reg_read(self._uc_mod.arm_const.UC_ARM_REG_R0)

    def secoc_verify(self, data_id: int, frames: bytes, lsb: int, mac: int) -> bool:
        """``flexlink_secoc_verify`` as the controller runs it on each authenticated sample: the FV
        rebuilt from its 16 ``lsb``, the MAC checked, the freshness state moved on success
        (profiled while a profile is on)."""
        n = self._secoc_frames(frames)
        self._profiled_call("flexlink_secoc_verify", self.symbols["emu_secoc_key"][0],
                            self.symbols["emu_secoc_freshness"][0], data_id, self.symbols["emu_secoc_frames"][0],
                            n, lsb, mac)
        return self._uc.reg_read(self._uc_mod.arm_const.UC_ARM_REG_R0) == 1

    def _op(self, op: int) -> None:
        self._call("emu_op", op)

    def arm(self) -> None:
        self._op(GoldenOp.ARM)

    def enable(self) -> None:
        self._op(GoldenOp.ENABLE)

    def disable(self) -> None:
        self._op(GoldenOp.DISABLE)

    def reset(self) -> None:
        self._op(GoldenOp.RESET)

    def on_sensor_timeout(self) -> None:
        self._op(GoldenOp.SENSOR_TIMEOUT)

    def set_learning(self, enabled: bool) -> None:
        self._op(GoldenOp.LEARNING_ON if enabled else GoldenOp.LEARNING_OFF)

    def corrupt_weight(self) -> None:
        self._op(GoldenOp.CORRUPT)

    def restore_initial_weights(self) -> None:
        self._op(GoldenOp.RESTORE_WEIGHTS)

    def flip_bit(self, byte_offset: int, bit: int) -> None:
        """Flip one bit of ``flexctl_t`` (fault injection: ``byte_offset`` from the struct start)."""
        self._call("emu_flip", byte_offset, bit)

    @property
    def weight_crc32(self) -> int:
        return struct.unpack("<I", self._read(self._ctl + self._crc_offset, 4))[0]

    def telemetry(self) -> dict[str, int]:
        """The integer telemetry (``flexctl_get_status``), as ``FixedController.telemetry`` keys."""
        self._call("emu_read")
        v = _STATUS.unpack(self._read(self.symbols["emu_status"][0], _STATUS.size))
        names = ("state", "fault_code", "learning_enabled", "signal_frac_bits", "weight_crc32", "torque_clamps",
                 "saturations", "sensor_timeouts", "faults", "learn_steps", "cost_tip_qs", "cost_torque_qs",
                 "cost_velocity_qs", "cost_strain_rate_qs", "e_tip_qs", "v_hub_qs", "dj_dtau_qs", "tau_prev_qs", "torque_q15")
        return dict(zip(names, v))

    def master_weights(self) -> tuple[list[int], list[int]]:
        self._call("emu_read")
        h = self.config.hidden_units
        n = h * COLUMNS
        data = self._read(self.symbols["emu_weights"][0], 8 * (n + h + 1))
        words = struct.unpack(f"<{n + h + 1}q", data)
        return list(words[:n]), list(words[n:])

    def weight_image_offsets(self) -> list[tuple[int, int]]:
        """(byte offset in flexctl_t, byte length) of the CRC-protected arrays: forward hidden,
        forward output, master hidden, master output."""
        h = self.config.hidden_units
        w_hidden, w_output, master = self._w_hidden_offset, self._w_output_offset, self._master_offset
        return [(w_hidden, 4 * h * COLUMNS), (w_output, 4 * (h + 1)), (master, 8 * h * COLUMNS),
                (master + 8 * h * COLUMNS, 8 * (h + 1))]


def profile_golden(config: ControllerConfig, cpu: str, data: bytes, build_root: str | Path | None = None,
                   skip: int = 3, hw_crc: bool = False, extra_cflags: Iterable[str] = ()) -> tuple[Profile, "CortexMController"]:
    """Replay golden ``data`` (``c_golden.golden_bytes``) in the emulator, profiling every step
    after the first ``skip`` (arming and the first, not yet learning, step)."""
    from firmware_model.c_golden import GoldenStep, apply_op, read_golden

    if build_root is None:
        import tempfile

        build_root = Path(tempfile.gettempdir()) / "flexlink-emu"
    elf = build_elf(config, cpu, build_root, extra_cflags, hw_crc)
    ctl = CortexMController(config, cpu, elf=elf, hw_crc=hw_crc)
    _, items = read_golden(data)
    k = 0
    for item in items:
        if isinstance(item, GoldenStep):
            if k == skip:
                ctl.start_profile()
            apply_op(ctl, item.op)
            truth = item.tip_truth_counts if config.tip_source == "truth" else None
            cmd = ctl.step(Measurement(item.encoder_counts, item.strain_adc, item.setpoint_counts, truth))
            if (cmd.torque_q15, int(cmd.state), ctl.weight_crc32) != (item.torque_q15, item.state, item.weight_crc32):
                raise RuntimeError(f"{cpu} emulation differs from the golden record at step {k}")
            k += 1
    return ctl.stop_profile(), ctl


@dataclass(frozen=True)
class SecocVector:
    """One authenticated message as the Python sender (``hil.can.secoc``) produced it."""

    data_id: int   # CAN id of the secured frame
    frames: bytes  # the secured frame(s), 8 bytes each
    fv: int        # the 64-bit freshness value
    mac: int       # the 32-bit truncated AES-CMAC Python computed


def profile_secoc(config: ControllerConfig, cpu: str, raw_key: bytes, vectors: Iterable[SecocVector],
                  build_root: str | Path | None = None,
                  extra_cflags: Iterable[str] = ()) -> tuple[Profile, Profile, "CortexMController"]:
    """Profile ``flexlink_secoc_verify`` on ``vectors`` in order (FVs rising, as a receiver sees them),
    then ``flexlink_secoc_mac`` on each; returns (verify, mac) profiles. Raises unless every emulated
    MAC equals the vector's, every verify accepts and the same frames with a flipped MAC bit are refused."""
    if build_root is None:
        import tempfile

        build_root = Path(tempfile.gettempdir()) / "flexlink-emu"
    vectors = list(vectors)
    ctl = CortexMController(config, cpu, elf=build_elf(config, cpu, build_root, extra_cflags))
    ctl.secoc_init(raw_key)
    ctl.start_profile()
    for k, v in enumerate(vectors):
        if not ctl.secoc_verify(v.data_id, v.frames, v.fv & 0xFFFF, v.mac):
            raise RuntimeError(f"{cpu}: flexlink_secoc_verify refused vector {k} (FV {v.fv})")
    verify = ctl.stop_profile()
    for k, v in enumerate(vectors):
        if ctl.secoc_verify(v.data_id, v.frames, (v.fv + 1) & 0xFFFF, v.mac ^ 1):
            raise RuntimeError(f"{cpu}: flexlink_secoc_verify accepted a flipped MAC bit (vector {k})")
    ctl.start_profile()
    for k, v in enumerate(vectors):
        mac = ctl.secoc_mac(v.data_id, v.frames, v.fv)
        if mac != v.mac:
            raise RuntimeError(f"{cpu}: flexlink_secoc_mac of vector {k} is 0x{mac:08X}, Python 0x{v.mac:08X}")
    return verify, ctl.stop_profile(), ctl
