"""A Cortex-M4 / M0+ in unicorn running a linked ELF, with a block profiler costed by the core's timing model.

``CortexM`` maps the ``MemoryMap`` (regions from the linker script, peripherals as MMIO hooks),
loads the ELF's allocated sections and calls its functions under the AAPCS (``call``: r0..r3,
arguments 5.. on the stack; the return address is the image's halt function). While a profile
is on, a basic-block hook records every executed block; each block is disassembled once with
capstone and costed with the ``Timing`` of the CPU (``classify``); branch taken or not is read
from the next executed block. Zero-wait-state memory is assumed (code and tables in SRAM /
CCM-SRAM, or flash behind an accelerator that never misses): a cycle *model* of the executed
instruction stream, not a cycle-accurate simulation of a particular MCU.
"""

from __future__ import annotations

import struct
from collections import Counter
from pathlib import Path

from firmware_model.cortex_m.classify import Insn, address_stall, classify, pipelines
from firmware_model.cortex_m.image import LINKER_SCRIPT
from firmware_model.cortex_m.memory_map import MemoryMap, Peripheral, memory_regions
from firmware_model.cortex_m.profile import Profile
from firmware_model.cortex_m.timing import TIMINGS

MAX_INSTRUCTIONS_PER_CALL = 50_000_000
TCG_BUFFER_BYTES = 64 << 20
"""unicorn's translated-code buffer: its 1 GiB default cannot be allocated where memory is scarce (the
user-mode-Linux vcan VM: "Could not allocate dynamic translator buffer"); the images here need a few MiB."""
STACK_REGION = "RAM"
"""The region whose top (minus 16 bytes) is the stack pointer of every call."""


def _elf_contents(path: Path) -> tuple[list[tuple[int, bytes]], dict[str, tuple[int, int]], list[tuple[int, int, str]]]:
    """(allocated sections as (address, bytes), symbols name -> (address, size), functions sorted)."""
    from elftools.elf.elffile import ELFFile
    from elftools.elf.sections import SymbolTableSection

    symbols: dict[str, tuple[int, int]] = {}
    functions: list[tuple[int, int, str]] = []
    segments: list[tuple[int, bytes]] = []
    with open(path, "rb") as f:
        elf_file = ELFFile(f)
        for section in elf_file.iter_sections():
            if section["sh_flags"] & 0x2 and section["sh_type"] != "SHT_NOBITS" and section["sh_size"]:
                segments.append((section["sh_addr"], section.data()))
            if isinstance(section, SymbolTableSection):
                for sym in section.iter_symbols():
                    if sym.name and sym["st_info"]["type"] in ("STT_FUNC", "STT_OBJECT"):
                        addr = sym["st_value"] & ~1 if sym["st_info"]["type"] == "STT_FUNC" else sym["st_value"]
                        symbols[sym.name] = (addr, sym["st_size"])
                        if sym["st_info"]["type"] == "STT_FUNC":
                            functions.append((addr, sym["st_size"], sym.name))
    return segments, symbols, sorted(functions)


class CortexM:
    """One core running ``elf`` (see module docstring); ``halt``: the function calls return to."""

    def __init__(self, elf: str | Path, cpu: str, memory_map: MemoryMap | None = None, halt: str = "flexctl_emu_halt") -> None:
        import capstone
        import capstone.arm as cs_arm
        import unicorn

        self.cpu = cpu
        self.timing = TIMINGS[cpu]
        self.elf_path = Path(elf)
        self.memory_map = memory_map if memory_map is not None else MemoryMap(memory_regions(LINKER_SCRIPT))
        self._uc_mod = unicorn
        self._cs_arm = cs_arm
        segments, self.symbols, self._functions = _elf_contents(self.elf_path)
        uc = unicorn.Uc(unicorn.UC_ARCH_ARM, unicorn.UC_MODE_THUMB | unicorn.UC_MODE_MCLASS)
        uc.ctl_set_tcg_buffer_size(TCG_BUFFER_BYTES)
        uc.ctl_set_cpu_model(unicorn.arm_const.UC_CPU_ARM_CORTEX_M0 if cpu == "cortex-m0plus"
                             else unicorn.arm_const.UC_CPU_ARM_CORTEX_M4)
        for region in self.memory_map.regions:
            uc.mem_map(region.base, region.size)
        for addr, data in segments:
            uc.mem_write(addr, data)
        for device in self.memory_map.peripherals:
            self._map_peripheral(uc, device)
        self.uc = uc
        self._cs = capstone.Cs(capstone.CS_ARCH_ARM, capstone.CS_MODE_THUMB | capstone.CS_MODE_MCLASS)
        self._cs.detail = True
        self._blocks: dict[tuple[int, int], list[Insn]] = {}
        self._it_open: dict[int, int] = {}  # block start -> instructions of an IT block still to come
        self._profile: Profile | None = None
        self._trace: list[tuple[int, int]] = []
        self._hook = None
        self._halt = self.symbols[halt][0]
        stack = self.memory_map.region(STACK_REGION)
        self._sp = stack.base + stack.size - 16

    @staticmethod
    def _map_peripheral(uc, device: Peripheral) -> None:
        uc.mmio_map(device.base, device.size, lambda _uc, offset, size, _data: device.read(offset, size), None,
                    lambda _uc, offset, size, value, _data: device.write(offset, size, value), None)

    # -- memory and calls --------------------------------------------------------------------
    def address(self, name: str) -> int:
        """The address of the ELF symbol ``name`` (a function's without the Thumb bit)."""
        return self.symbols[name][0]

    def read(self, addr: int, size: int) -> bytes:
        """``size`` bytes of memory from ``addr``."""
        return bytes(self.uc.mem_read(addr, size))

    def write(self, addr: int, data: bytes) -> None:
        """Store ``data`` at ``addr``."""
        self.uc.mem_write(addr, data)

    def i32(self, name: str) -> int:
        """The int32 object ``name``."""
        return struct.unpack("<i", self.read(self.address(name), 4))[0]

    def r0(self) -> int:
        """Register r0 (a function's 32-bit result after ``call``)."""
        return self.uc.reg_read(self._uc_mod.arm_const.UC_ARM_REG_R0)

    def call(self, name: str, *args: int) -> None:
        """Call ``name`` under the AAPCS: 32-bit words ``args`` in r0..r3, the rest on the stack (at most 4)."""
        uc = self.uc
        a = self._uc_mod.arm_const
        if len(args) > 8:
            raise ValueError("at most 8 argument words")
        for reg, value in zip((a.UC_ARM_REG_R0, a.UC_ARM_REG_R1, a.UC_ARM_REG_R2, a.UC_ARM_REG_R3), args):
            uc.reg_write(reg, value & 0xFFFFFFFF)
        if len(args) > 4:
            uc.mem_write(self._sp, struct.pack(f"<{len(args) - 4}I", *(v & 0xFFFFFFFF for v in args[4:])))
        uc.reg_write(a.UC_ARM_REG_SP, self._sp)
        uc.reg_write(a.UC_ARM_REG_LR, self._halt | 1)
        uc.emu_start(self.address(name) | 1, self._halt, count=MAX_INSTRUCTIONS_PER_CALL)
        pc = uc.reg_read(a.UC_ARM_REG_PC)
        if pc != self._halt:
            raise RuntimeError(f"{name} did not return (pc 0x{pc:08X})")

    def profiled_call(self, name: str, *args: int) -> None:
        """``call``, accounted in the current profile (if any) as one call of ``name``, with the
        cycles the peripherals held the bus."""
        self._trace = []
        for device in self.memory_map.peripherals:
            device.take_wait_cycles()
        self.call(name, *args)
        if self._profile is None:
            return
        self._account(self._profile, self._trace, self._halt)
        for device in self.memory_map.peripherals:
            stall = device.take_wait_cycles()
            if stall:
                cls = f"{device.name} wait"
                self._profile.classes[cls] += 0
                self._profile.class_cycles[cls] += stall
                self._profile.function_cycles[device.wait_function] += stall
                self._profile.cycles += stall
                self._profile.per_call_cycles[-1] += stall

    # -- profiling ---------------------------------------------------------------------------
    def start_profile(self) -> Profile:
        """Profile every following ``profiled_call`` until ``stop_profile``."""
        self._profile = Profile(self.cpu)
        if self._hook is None:
            self._hook = self.uc.hook_add(self._uc_mod.UC_HOOK_BLOCK, self._on_block)
            self.uc.ctl_flush_tb()  # blocks translated before the hook do not call it
        return self._profile

    def stop_profile(self) -> Profile:
        """End the profile and return it."""
        profile = self._profile
        if self._hook is not None:
            self.uc.hook_del(self._hook)
            self.uc.ctl_flush_tb()
            self._hook = None
        self._profile = None
        return profile

    def executed(self, trace: list[tuple[int, int]] | None = None) -> Counter:
        """Executions per instruction address of the last profiled call (or of ``trace``)."""
        counts: Counter = Counter()
        for addr, size in self._trace if trace is None else trace:
            for insn in self._block(addr, size):
                counts[insn.address] += 1
        return counts

    def instruction(self, address: int) -> Insn:
        """The decoded instruction at ``address`` (of a block already executed while profiling)."""
        for insns in self._blocks.values():
            for insn in insns:
                if insn.address == address:
                    return insn
        raise KeyError(hex(address))

    def _on_block(self, uc, address, size, user_data) -> None:
        self._trace.append((address, size))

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

    def _block(self, addr: int, size: int) -> list[Insn]:
        key = (addr, size)
        insns = self._blocks.get(key)
        if insns is None:
            insns = self._decode(addr, size)
            self._blocks[key] = insns
        return insns

    def _decode(self, addr: int, size: int) -> list[Insn]:
        a = self._cs_arm
        insns = []
        prev = None
        # unicorn may end a block right after an IT: the block that follows starts inside the IT
        # block, where capstone, decoding it alone, cannot see the condition
        it_left = self._it_open.pop(addr, 0)
        for ci in self._cs.disasm(self.read(addr, size), addr):
            cls, cycles, taken = classify(ci, self.timing, a)
            if cls == "load" and prev is not None and pipelines(prev, ci, self.cpu, a):
                cls, cycles = "load pipelined", self.timing.load_pipelined
            elif cls in ("load", "store", "double") and prev is not None and address_stall(prev, ci, self.cpu, self.timing, a):
                cls, cycles = cls + " (address stall)", cycles + 1
            cond = it_left > 0 or ci.cc not in (a.ARM_CC_AL, a.ARM_CC_INVALID)
            it_left = len(ci.mnemonic) - 1 if ci.id == a.ARM_INS_IT else max(it_left - 1, 0)
            insns.append(Insn(ci.address, ci.size, f"{ci.mnemonic} {ci.op_str}", cls, cycles, taken,
                              self._function_of(ci.address), cond))
            prev = ci
        if it_left:
            self._it_open[addr + size] = it_left
        if sum(i.size for i in insns) != size:
            raise RuntimeError(f"capstone decoded {sum(i.size for i in insns)} of {size} bytes at 0x{addr:08X}")
        return insns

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
