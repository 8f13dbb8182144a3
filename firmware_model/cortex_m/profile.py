"""A profile of emulated calls: executed instructions and modelled cycles per function and per timing class."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field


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
