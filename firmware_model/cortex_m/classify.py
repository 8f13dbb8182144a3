"""Thumb instructions (capstone) to timing classes and cycles, with the M4's pipelining and address-stall rules."""

from __future__ import annotations

from dataclasses import dataclass

from firmware_model.cortex_m.timing import Timing


@dataclass(frozen=True)
class Insn:
    """One decoded, costed instruction of an executed block."""

    address: int
    size: int
    text: str
    cls: str               # timing class (the key of Profile.classes)
    cycles: int            # cost when it falls through (not taken / executed)
    taken_cycles: int      # cost when control leaves the block through it (0: not a branch)
    function: str
    conditional: bool      # has a condition (Bcc, or inside an IT block)


def classify(insn, timing: Timing, cs_arm) -> tuple[str, int, int]:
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


def pipelines(prev, cur, cpu: str, cs_arm) -> bool:
    """Cortex-M4: a load right after a single load whose result it does not address with."""
    a = cs_arm
    if cpu != "cortex-m4":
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


def address_stall(prev, cur, cpu: str, timing: Timing, cs_arm) -> bool:
    """Cortex-M4: a load/store whose address uses the result of the data-processing
    instruction right before it waits one cycle (no forwarding path to the AGU)."""
    a = cs_arm
    if cpu != "cortex-m4" or classify(prev, timing, a)[0] not in ("ALU", "mul", "mla", "long multiply"):
        return False
    if prev.id == a.ARM_INS_IT:
        return False
    written = set(prev.regs_access()[1])
    for op in cur.operands:
        if op.type == a.ARM_OP_MEM and written & {op.mem.base, op.mem.index}:
            return True
    return False
