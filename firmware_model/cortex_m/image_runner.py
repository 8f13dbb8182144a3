"""The linked firmware image (``make image``) running on the emulated flexlink-M4 board, interrupt by interrupt.

``ImageRunner`` loads the ELF into a ``CortexM`` (unicorn) whose memory map is the image's linker
script plus the board's peripherals (``board``; the CRC unit with ``hw_crc``), writes the 16-byte
SecOC key into the key page and the persisted NVM page into flash (a commissioning step before power
on), then:

- ``boot()`` runs from ``Reset_Handler`` (vector word 1, SP = vector word 0) until the PC reaches the
  ``wfi`` inside ``hal_wait_for_interrupt``: the image waits for interrupts;
- ``irq(n)`` raises interrupt ``n`` without NVIC emulation: the hardware's 8-word exception frame is
  stacked below the waiting MSP, the handler in vector slot 16 + n runs with LR = the ``wfi``
  address (a sentinel: the handlers are plain AAPCS functions) until it returns there. It returns an
  ``IsrRecord``: executed instructions, modelled cycles (``timing`` tables, zero wait states, CRC-unit
  waits, plus ``EXCEPTION_ENTRY_CYCLES`` + ``EXCEPTION_RETURN_CYCLES``), host time, and the frames the
  image sent (``board.CanFrame``).

Cycles are counted with a basic-block hook (``profile="block"``): a hook in C (``NativeBlockTrace``,
built once with the host compiler) records (address, size) of every executed block into a buffer, no
Python call per block; each distinct block is decoded once with capstone and costed with the core's
``Timing`` (``CortexM._block``: pipelined loads, address stalls, IT blocks, ``BlockCycles``), and the
trace is costed with numpy; a taken branch is read from the next block's address. ``profile="insn"`` counts with a per-instruction hook instead
(the slow reference), ``profile="off"`` runs with no hook (instructions and cycles 0).

``stack_bytes()`` is the high-water mark of the painted stack (``_stack_bottom`` .. ``_stack_top``,
``EMU_STACK_PAINT``); ``image_sizes`` reads flash and RAM use from the linker map.
"""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_model.build_cache import build_once, inputs_digest
from firmware_model.c_bundle import C_DIR, write_generated
from firmware_model.config import ControllerConfig
from firmware_model.cortex_m.image import ARM_GCC, default_build_root
from firmware_model.cortex_m.crc_unit import HW_CRC_FLAGS
from firmware_model.weights import Weights

from firmware_model.cortex_m.board import KEY_BYTES, KEY_PAGE, Board, CanFrame, make_board
from firmware_model.cortex_m.crc_unit import CrcUnit
from firmware_model.cortex_m.emulator import CortexM
from firmware_model.cortex_m.memory_map import MemoryMap, Region, memory_regions

CLOCK_HZ = 170_000_000
"""The modelled core clock (STM32G474-class) [Hz]."""
STACK_PAINT = 0xA5A5_A5A5
EXCEPTION_FRAME_BYTES = 32
"""r0-r3, r12, lr, pc, xPSR: what the core stacks on exception entry (no FPU context)."""
EXCEPTION_ENTRY_CYCLES = 12
EXCEPTION_RETURN_CYCLES = 10
"""Cortex-M4 interrupt latency and exception return, zero wait states (ARM DDI 0439 section 5.5)."""
VECTOR_IRQ_BASE = 16
IRQ_CAN_RX = 0
IRQ_CONTROL_TIMER = 1
"""The on-drive board's 8 ms control timer; on the HIL board the idle tick (the periodic work when no frame comes)."""
MAX_BLOCKS_PER_CALL = 5_000_000
"""A handler that runs this many blocks without returning is stopped (a hung image)."""
PROFILES = ("block", "insn", "off")
_WFI = b"\x30\xbf"


@dataclass(frozen=True)
class ImageFiles:
    """A built image: the ELF, its linker map and the linker script it was linked with."""

    elf: Path
    map: Path
    linker_script: Path


def image_target_available() -> bool:
    """True when the bundle's Makefile has the ``image`` target and its linker script exists (and the cross
    compiler is installed): ``build_image`` can run."""
    makefile = (C_DIR / "Makefile").read_text()
    return (re.search(r"^image\s*:", makefile, re.M) is not None and (C_DIR / "board" / "flexlink-m4.ld").exists()
            and shutil.which(ARM_GCC) is not None)


def board_has_crc_unit() -> bool:
    """True when a board layer provides ``flexctl_hal_crc32`` (the CRC-unit build, ``crc_unit.HW_CRC_FLAGS``)."""
    return any("flexctl_hal_crc32" in p.read_text() for p in (C_DIR / "board").glob("*.c"))


def _weights_key(weights: Weights | None) -> str:
    """The weights as a cache-key string (``none``: drawn from the configuration's seed)."""
    if weights is None:
        return "none"
    return weights.hidden.tobytes().hex() + weights.output.tobytes().hex()


def build_image(config: ControllerConfig, dbc_path: Path, board: str = "hil", weights: Weights | None = None,
                hw_crc: bool = True, build_root: str | Path | None = None) -> ImageFiles:
    """``make image BOARD=<board>`` of the bundle written for ``config`` and ``weights`` (the CAN code from
    ``dbc_path``), cached per inputs under ``build_root`` (default ``<tmp>/flexlink-emu``); ``hw_crc``: the
    CRC-unit build (``crc_unit.HW_CRC_FLAGS``), else the software CRC."""
    flags = " ".join(HW_CRC_FLAGS if hw_crc else ())
    version = subprocess.run([ARM_GCC, "--version"], capture_output=True, text=True, check=True).stdout
    board_dir = C_DIR / "board"
    extra = (board, flags, version, dbc_path.read_text(), _weights_key(weights),
             *(p.name + p.read_text() for p in sorted(board_dir.iterdir()) if p.is_file()))
    root = Path(build_root) if build_root is not None else default_build_root()
    out = root / f"image-{board}-{inputs_digest(C_DIR, config, extra)}"
    stem = "flexlink-m4" if board == "hil" else f"flexlink-m4-{board}"

    def build(tmp: Path) -> None:
        write_generated(tmp, config, weights, dbc_path)
        result = subprocess.run(["make", "-C", str(tmp), "-s", "image", f"BOARD={board}", f"EXTRA_CFLAGS={flags}"],
                                capture_output=True, text=True)
        if result.returncode != 0:
            raise RuntimeError(f"make image BOARD={board} failed in {tmp}:\n{result.stdout}\n{result.stderr}")

    elf = build_once(out, f"build/{stem}.elf", build)
    return ImageFiles(elf, elf.with_suffix(".map"), out / "board" / "flexlink-m4.ld")


@dataclass(frozen=True)
class IsrRecord:
    """One interrupt: ``irq`` number, executed ``instructions``, modelled ``cycles`` (exception entry and
    return included), ``host_s`` [s] the emulation took, and the CAN frames ``sent`` in order."""

    irq: int
    instructions: int
    cycles: int
    host_s: float
    sent: tuple[CanFrame, ...]


@dataclass
class _BlockCost:
    instructions: int
    cycles: int        # all instructions falling through
    taken_extra: int   # added when control leaves through the last instruction (a taken branch)


@dataclass(frozen=True)
class ImageSizes:
    """Flash and RAM use [bytes] from the linker map: ``flash_bytes`` every loaded section in FLASH
    (code, tables, the .data initialisers), ``ram_bytes`` every section in RAM plus the stack region
    when no section holds it, ``stack_reserved_bytes`` the painted stack region."""

    flash_bytes: int
    ram_bytes: int
    stack_reserved_bytes: int


_MAP_SECTION = re.compile(r"^(\.[\w.]+)\s+0x([0-9a-fA-F]+)\s+0x([0-9a-fA-F]+)(?:\s+load address 0x([0-9a-fA-F]+))?", re.M)


_NO_INIT = (".bss", ".noinit", ".stack", ".heap")
"""RAM output sections without initialisers in flash (the map gives them a load address all the same)."""


def image_sizes(map_path: Path, regions: tuple[Region, ...], stack: tuple[int, int]) -> ImageSizes:
    """Flash and RAM use from GNU ld's ``-Map`` file (output sections, one line or name-then-address
    lines); ``stack``: the painted stack region (bottom, top) [addresses]."""
    text = re.sub(r"^(\.[\w.]+)\n\s+", r"\1 ", map_path.read_text(), flags=re.M)
    start = text.find("Linker script and memory map")
    flash = next(r for r in regions if r.name.upper().startswith("FLASH"))
    ram = next(r for r in regions if r.name.upper().startswith("RAM"))
    flash_bytes = ram_bytes = 0
    ram_spans = []
    for m in _MAP_SECTION.finditer(text, max(start, 0)):
        addr, size = int(m.group(2), 16), int(m.group(3), 16)
        load = int(m.group(4), 16) if m.group(4) else addr
        if not size:
            continue
        if ram.base <= addr < ram.base + ram.size:
            ram_bytes += size
            ram_spans.append((addr, addr + size))
            initialised = not m.group(1).startswith(_NO_INIT)
            if initialised and m.group(4) and flash.base <= load < flash.base + flash.size:
                flash_bytes += size  # .data: its initialisers are in flash
        elif flash.base <= addr < flash.base + flash.size:
            flash_bytes += size
    bottom, top = stack
    if not any(lo <= bottom and top <= hi for lo, hi in ram_spans):
        ram_bytes += top - bottom
    return ImageSizes(flash_bytes, ram_bytes, top - bottom)


def _load_image(elf: Path) -> list[tuple[int, bytes]]:
    """(physical address, bytes) of every PT_LOAD segment: the flash contents, .data's initial values
    at their load address (``CortexM`` loads sections at their run address)."""
    from elftools.elf.elffile import ELFFile

    with open(elf, "rb") as f:
        return [(seg["p_paddr"], seg.data()) for seg in ELFFile(f).iter_segments()
                if seg["p_type"] == "PT_LOAD" and seg["p_filesz"]]


def _linker_symbols(elf: Path, names: tuple[str, ...]) -> dict[str, int]:
    """The values of the ELF symbols ``names`` (linker-script symbols have no type); KeyError names a missing one."""
    from elftools.elf.elffile import ELFFile

    with open(elf, "rb") as f:
        table = ELFFile(f).get_section_by_name(".symtab")
        found = {sym.name: sym["st_value"] for sym in table.iter_symbols() if sym.name in names}
    missing = [n for n in names if n not in found]
    if missing:
        raise KeyError(f"{elf}: no symbol {', '.join(missing)} (the board contract's painted stack)")
    return found


@dataclass
class RunnerStats:
    """Every interrupt the runner raised: per-ISR instructions, cycles and host time [s]."""

    records: list[IsrRecord] = field(default_factory=list)
    boot_instructions: int = 0
    boot_cycles: int = 0


class ImageRunner:
    """The image ``elf`` on ``board`` ("hil" or "drive"), see the module docstring.

    ``linker_script``: the image's script (its ``MEMORY`` block is mapped); ``key``: the 16-byte SecOC key
    written to the key page (None: the page stays erased, unprovisioned); ``nvm_file``: the persisted NVM
    page (loaded if it exists; ``save_nvm`` writes it); ``hw_crc``: map the CRC unit; ``profile``: one of
    ``PROFILES``; ``native_trace``: record the blocks with the C hook (``NativeBlockTrace``) when a host C
    compiler can build it, else (or False) with a Python callback per block.
    """

    def __init__(self, elf: str | Path, linker_script: str | Path, board: str = "hil", *, key: bytes | None = None,
                 nvm_file: str | Path | None = None, hw_crc: bool = False, profile: str = "block",
                 native_trace: bool = True) -> None:
        if profile not in PROFILES:
            raise ValueError(f"profile = {profile!r} is not allowed; choose one of {', '.join(PROFILES)}")
        if key is not None and len(key) != KEY_BYTES:
            raise ValueError(f"key is {len(key)} bytes; the key page holds {KEY_BYTES}")
        self.board: Board = make_board(board)
        self.regions = memory_regions(Path(linker_script))
        peripherals = self.board.peripherals() + ([CrcUnit()] if hw_crc else [])
        self.machine = CortexM(elf, "cortex-m4", MemoryMap(self.regions, peripherals), halt="hal_wait_for_interrupt")
        m = self.machine
        self._uc = m.uc
        self._arm = m._uc_mod.arm_const
        for region in self.regions:
            if not region.name.upper().startswith("RAM"):
                m.write(region.base, b"\xff" * region.size)  # erased flash (FLASH, KEYPAGE, NVM, ...)
        for paddr, data in _load_image(Path(elf)):
            m.write(paddr, data)  # what a flash programmer writes: .data's initialisers at their load address
        self.board.nvm.attach(m.read, m.write)
        self.nvm_file = Path(nvm_file) if nvm_file is not None else None
        if self.nvm_file is not None:
            self.board.nvm.load(self.nvm_file)
        if key is not None:
            m.write(KEY_PAGE, key)
        self.wfi_address = self._find_wfi()
        linker_symbols = _linker_symbols(Path(elf), ("_stack_bottom", "_stack_top"))
        self.stack_region = (linker_symbols["_stack_bottom"], linker_symbols["_stack_top"])
        self.profile = profile
        self.stats = RunnerStats()
        self.block_cycles = BlockCycles(m)
        self.insn_cycles = InsnCycles(m)
        self._trace: list[tuple[int, int]] = []
        self._msp: int | None = None
        self._peripherals = peripherals
        self._native: NativeBlockTrace | None = None
        if profile == "block":
            library = NativeBlockTrace.available() if native_trace else None
            if library is not None:
                self._native = NativeBlockTrace(self._uc, library)
            else:
                self._uc.hook_add(m._uc_mod.UC_HOOK_BLOCK, self._on_block)
        elif profile == "insn":
            self._uc.hook_add(m._uc_mod.UC_HOOK_CODE, self.insn_cycles.on_insn)

    # -- image facts ----------------------------------------------------------------------
    def _find_wfi(self) -> int:
        addr, size = self.machine.symbols["hal_wait_for_interrupt"]
        code = self.machine.read(addr, max(size, 2))
        for off in range(0, len(code) - 1, 2):
            if code[off:off + 2] == _WFI:
                return addr + off
        raise RuntimeError("hal_wait_for_interrupt holds no wfi instruction")

    def vector(self, slot: int) -> int:
        """Word ``slot`` of the vector table at the flash base (Thumb bit kept)."""
        return struct.unpack("<I", self.machine.read(self.regions[0].base + 4 * slot, 4))[0]

    def stack_bytes(self) -> int:
        """High-water mark of the painted stack [bytes]: from ``_stack_top`` down to the lowest overwritten word."""
        bottom, top = self.stack_region
        words = struct.unpack(f"<{(top - bottom) // 4}I", self.machine.read(bottom, top - bottom))
        for k, word in enumerate(words):
            if word != STACK_PAINT:
                return top - (bottom + 4 * k)
        return 0

    def sizes(self, map_path: str | Path) -> ImageSizes:
        """Flash and RAM use from the image's linker map (``image_sizes``)."""
        return image_sizes(Path(map_path), self.regions, self.stack_region)

    def has_symbol(self, name: str) -> bool:
        """True when the image defines the function or object ``name``."""
        return name in self.machine.symbols

    def read_symbol(self, name: str) -> bytes:
        """The bytes of the object ``name`` (its ELF size)."""
        addr, size = self.machine.symbols[name]
        return self.machine.read(addr, size)

    def write_u32(self, name: str, value: int, offset: int = 0) -> None:
        """Store the 32-bit ``value`` at byte ``offset`` of the object ``name`` (a run-time setting in RAM)."""
        self.machine.write(self.machine.symbols[name][0] + offset, struct.pack("<I", value & 0xFFFF_FFFF))

    def save_nvm(self) -> None:
        """Persist the NVM page to ``nvm_file``."""
        if self.nvm_file is None:
            raise ValueError("the runner was made without an nvm_file")
        self.board.nvm.save(self.nvm_file)

    # -- running --------------------------------------------------------------------------
    def boot(self) -> tuple[CanFrame, ...]:
        """Reset: run ``Reset_Handler`` until the image waits in ``wfi``; the frames it sent."""
        a = self._arm
        self._uc.reg_write(a.UC_ARM_REG_SP, self.vector(0))
        instructions, cycles, _ = self._run(self.vector(1), self.vector(0))
        self._msp = self._uc.reg_read(a.UC_ARM_REG_SP)
        self.stats.boot_instructions, self.stats.boot_cycles = instructions, cycles
        return tuple(self.board.can.take_tx())

    def has_handler(self, irq: int) -> bool:
        """True when vector slot 16 + ``irq`` holds a handler (not 0)."""
        return self.vector(VECTOR_IRQ_BASE + irq) != 0

    def irq(self, irq: int) -> IsrRecord:
        """Raise interrupt ``irq`` (see module docstring) and return its record."""
        if self._msp is None:
            raise RuntimeError("boot() the image before raising interrupts")
        handler = self.vector(VECTOR_IRQ_BASE + irq)
        if handler == 0:
            raise ValueError(f"irq {irq}: vector slot {VECTOR_IRQ_BASE + irq} holds no handler")
        sp = (self._msp - EXCEPTION_FRAME_BYTES) & ~7
        pc = self._uc.reg_read(self._arm.UC_ARM_REG_PC)
        self.machine.write(sp, struct.pack("<8I", 0, 0, 0, 0, 0, self.wfi_address | 1, pc | 1, 0x0100_0000))
        self._uc.reg_write(self._arm.UC_ARM_REG_SP, sp)
        started = time.perf_counter()
        instructions, cycles, _ = self._run(handler, sp)
        host_s = time.perf_counter() - started
        if self.profile != "off":
            cycles += EXCEPTION_ENTRY_CYCLES + EXCEPTION_RETURN_CYCLES
        record = IsrRecord(irq, instructions, cycles, host_s, tuple(self.board.can.take_tx()))
        self.stats.records.append(record)
        return record

    def _run(self, start: int, sp: int) -> tuple[int, int, int]:
        """Run from ``start`` with SP = ``sp`` and LR = the sentinel until the PC reaches ``wfi_address``;
        (instructions, cycles, blocks)."""
        a, uc = self._arm, self._uc
        uc.reg_write(a.UC_ARM_REG_SP, sp)
        uc.reg_write(a.UC_ARM_REG_LR, self.wfi_address | 1)
        for device in self._peripherals:
            device.take_wait_cycles()
        self._trace = []
        if self._native is not None:
            self._native.reset()
        self.insn_cycles.reset()
        uc.emu_start(start | 1, self.wfi_address)
        pc = uc.reg_read(a.UC_ARM_REG_PC)
        if pc != self.wfi_address:
            raise RuntimeError(f"the handler at 0x{start:08X} did not return (pc 0x{pc:08X})")
        stall = sum(device.take_wait_cycles() for device in self._peripherals)
        if self._native is not None:
            blocks = self._native.blocks()
            instructions, cycles = self.block_cycles.cost_array(blocks, self.wfi_address)
            return instructions, cycles + stall, len(blocks)
        if self.profile == "block":
            instructions, cycles = self.block_cycles.cost(self._trace, self.wfi_address)
            return instructions, cycles + stall, len(self._trace)
        if self.profile == "insn":
            instructions, cycles = self.insn_cycles.total(self.wfi_address)
            return instructions, cycles + stall, 0
        return 0, 0, 0

    def last_trace(self) -> list[tuple[int, int]]:
        """(address, size) of every block the last ``boot`` / ``irq`` executed (``profile="block"``)."""
        if self._native is not None:
            return [(int(a), int(n)) for a, n in self._native.blocks()]
        return list(self._trace)

    def _on_block(self, uc, address: int, size: int, user_data) -> None:
        trace = self._trace
        trace.append((address, size))
        if len(trace) > MAX_BLOCKS_PER_CALL:
            uc.emu_stop()


class BlockCycles:
    """Instructions and modelled cycles of executed block traces on ``machine``: each (address, size) block
    decoded and costed once (``CortexM._block``), so an executed block costs one dictionary lookup."""

    def __init__(self, machine: CortexM) -> None:
        import numpy as np

        self.machine = machine
        self._costs: dict[tuple[int, int], _BlockCost] = {}
        self._sorted_keys = np.zeros(0, dtype=np.uint64)  # address << 16 | size, sorted
        self._sorted_rows = np.zeros((0, 3), dtype=np.int64)  # instructions, cycles, taken extra

    def _block_cost(self, key: tuple[int, int]) -> _BlockCost:
        insns = self.machine._block(*key)
        last = insns[-1]
        extra = last.taken_cycles - last.cycles if last.taken_cycles else 0
        cost = _BlockCost(len(insns), sum(i.cycles for i in insns), extra)
        self._costs[key] = cost
        return cost

    def cost_array(self, blocks, end: int) -> tuple[int, int]:
        """``cost`` of an (n, 2) array of (address, size), vectorised: each distinct block looked up once."""
        import numpy as np

        if len(blocks) == 0:
            return 0, 0
        keys = blocks[:, 0].astype(np.uint64) << np.uint64(16) | blocks[:, 1].astype(np.uint64)
        idx = self._lookup(keys)
        if idx is None:  # blocks not costed yet: cost them once, then look up again
            known = set(self._sorted_keys.tolist())
            new = [int(k) for k in np.unique(keys) if int(k) not in known]
            rows = [self._as_row((k >> 16, k & 0xFFFF)) for k in new]
            all_keys = np.concatenate([self._sorted_keys, np.array(new, dtype=np.uint64)])
            all_rows = np.concatenate([self._sorted_rows, np.array(rows, dtype=np.int64).reshape(-1, 3)])
            order = np.argsort(all_keys)
            self._sorted_keys, self._sorted_rows = all_keys[order], all_rows[order]
            idx = self._lookup(keys)
        rows = self._sorted_rows[idx]
        nexts = np.append(blocks[1:, 0], np.uint32(end))
        taken = nexts != blocks[:, 0] + blocks[:, 1]
        return int(rows[:, 0].sum()), int(rows[:, 1].sum() + rows[taken, 2].sum())

    def _lookup(self, keys):
        """Indices of ``keys`` in the sorted table of costed blocks, None when one is missing."""
        import numpy as np

        idx = np.searchsorted(self._sorted_keys, keys)
        if len(self._sorted_keys) == 0 or idx.max() >= len(self._sorted_keys) or \
                not np.array_equal(self._sorted_keys[idx], keys):
            return None
        return idx

    def _as_row(self, key: tuple[int, int]) -> tuple[int, int, int]:
        cost = self._costs.get(key) or self._block_cost(key)
        return cost.instructions, cost.cycles, cost.taken_extra

    def cost(self, trace: list[tuple[int, int]], end: int) -> tuple[int, int]:
        """(instructions, cycles) of ``trace`` ((address, size) per executed block) ending at address ``end``:
        a block left other than to its fall-through address ended in a taken branch."""
        costs = self._costs
        instructions = cycles = 0
        nexts = [k[0] for k in trace[1:]] + [end]
        for key, nxt in zip(trace, nexts):
            cost = costs.get(key) or self._block_cost(key)
            instructions += cost.instructions
            cycles += cost.cycles
            if nxt != key[0] + key[1]:
                cycles += cost.taken_extra
        return instructions, cycles


class InsnCycles:
    """The per-instruction-hook reference (``on_insn`` as a unicorn ``UC_HOOK_CODE`` callback): instructions and
    cycles, each instruction costed on its own (no pipelining or address-stall context, so its cycles are not
    the block model's; its instruction count is exact but for failed IT conditions, which unicorn skips)."""

    def __init__(self, machine: CortexM) -> None:
        self.machine = machine
        self._costs: dict[int, tuple[int, int]] = {}
        self.reset()

    def reset(self) -> None:
        """Start a new count."""
        self.instructions = self.cycles = self._next = self._taken_extra = 0

    def on_insn(self, uc, address: int, size: int, user_data) -> None:
        """The hook: one executed instruction at ``address``."""
        if self._next and address != self._next:
            self.cycles += self._taken_extra  # the previous instruction branched
        cost = self._costs.get(address)
        if cost is None:
            insn = self.machine._block(address, size)[0]
            cost = (insn.cycles, insn.taken_cycles - insn.cycles if insn.taken_cycles else 0)
            self._costs[address] = cost
        self.instructions += 1
        self.cycles += cost[0]
        self._next = address + size
        self._taken_extra = cost[1]

    def total(self, end: int) -> tuple[int, int]:
        """(instructions, cycles) of the count, control having left to ``end``."""
        return self.instructions, self.cycles + (self._taken_extra if self._next and self._next != end else 0)


_TRACE_C = r"""
#include <stdint.h>
typedef struct { uint32_t *buf; uint32_t cap; uint32_t n; } flexlink_trace_t;
/* unicorn UC_HOOK_BLOCK callback: (address, size) of every executed block into buf, counted in n */
void flexlink_trace_block(void *uc, uint64_t address, uint32_t size, void *user)
{
    flexlink_trace_t *t = (flexlink_trace_t *)user;
    (void)uc;
    if (t->n < t->cap) {
        t->buf[2u * t->n] = (uint32_t)address;
        t->buf[2u * t->n + 1u] = size;
    }
    t->n++;
}
"""
TRACE_CAPACITY_BLOCKS = 1 << 21
"""Blocks one interrupt may execute before the native trace overflows (an error, never a wrong count)."""


def _trace_library() -> Path | None:
    """The native block-trace hook (``_TRACE_C``) built with the host C compiler, cached; None without one."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    import hashlib

    out = default_build_root() / f"block-trace-{hashlib.sha256(_TRACE_C.encode()).hexdigest()[:12]}"

    def build(tmp: Path) -> None:
        tmp.mkdir(parents=True, exist_ok=True)
        (tmp / "trace.c").write_text(_TRACE_C)
        subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(tmp / "libtrace.so"), str(tmp / "trace.c")],
                       check=True, capture_output=True)

    try:
        return build_once(out, "libtrace.so", build)
    except (OSError, subprocess.CalledProcessError):
        return None


class NativeBlockTrace:
    """A UC_HOOK_BLOCK hook in C (``_TRACE_C``) that records the executed blocks into a numpy buffer: no Python
    call per block. ``available()`` is False without a host C compiler (the runner then hooks in Python)."""

    def __init__(self, uc, library: Path) -> None:
        import ctypes

        import numpy as np
        from unicorn.unicorn_py3.unicorn import uc_hook_h, uclib

        class _Trace(ctypes.Structure):
            _fields_ = [("buf", ctypes.POINTER(ctypes.c_uint32)), ("cap", ctypes.c_uint32), ("n", ctypes.c_uint32)]

        self._np = np
        self._lib = ctypes.CDLL(str(library))
        self.buffer = np.zeros(2 * TRACE_CAPACITY_BLOCKS, dtype=np.uint32)
        self._trace = _Trace(self.buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_uint32)), TRACE_CAPACITY_BLOCKS, 0)
        handle = uc_hook_h()
        status = uclib.uc_hook_add(uc._uch, ctypes.byref(handle), 1 << 3,  # UC_HOOK_BLOCK
                                   ctypes.cast(self._lib.flexlink_trace_block, ctypes.c_void_p),
                                   ctypes.cast(ctypes.byref(self._trace), ctypes.c_void_p),
                                   ctypes.c_uint64(1), ctypes.c_uint64(0))
        if status != 0:
            raise RuntimeError(f"uc_hook_add of the native block trace failed ({status})")

    @staticmethod
    def available() -> Path | None:
        """The hook's library, or None when it cannot be built here."""
        return _trace_library()

    def reset(self) -> None:
        """Start a new trace."""
        self._trace.n = 0

    def blocks(self):
        """The trace since ``reset``: an (n, 2) uint32 array of (address, size)."""
        n = self._trace.n
        if n > TRACE_CAPACITY_BLOCKS:
            raise RuntimeError(f"an interrupt executed {n} blocks, beyond the trace's {TRACE_CAPACITY_BLOCKS}")
        return self.buffer[:2 * n].reshape(n, 2)
