"""Cycles per instruction class of the Cortex-M4 and Cortex-M0+ (TRM tables, zero-wait-state memory)."""

from __future__ import annotations

from dataclasses import dataclass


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
