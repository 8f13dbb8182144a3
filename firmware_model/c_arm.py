"""Cortex-M build report of a firmware bundle: sizes, the worst stack depth of ``flexctl_step``, symbols."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path
from typing import NamedTuple

CORE_OBJECTS = ("flexctl", "flexctl_crc", "fixed", "tables", "flexctl_tables")
FORBIDDEN_SYMBOLS = re.compile(r"^(__aeabi_[fd]\w*|malloc|free|calloc|realloc|__aeabi_[fd]2\w*)$")


class ArmReport(NamedTuple):
    """``make <cpu>`` in a bundle: sizes [bytes], worst stack depth of ``flexctl_step``, symbols."""

    cpu: str
    core_text: int        # controller objects (CORE_OBJECTS): code + const tables
    core_data: int
    core_bss: int
    all_text: int         # with the CAN code and flexlink_app (the relocatable link)
    all_data: int
    all_bss: int
    step_stack_bytes: int # deepest call chain below flexctl_step (GCC -fcallgraph-info=su)
    stack_unknown: tuple[str, ...]  # callees without stack information (libgcc helpers)
    undefined: tuple[str, ...]
    forbidden: tuple[str, ...]      # undefined float / allocation symbols (must be empty)


def stack_depth(ci_files: list[Path], root: str) -> tuple[int, tuple[str, ...]]:
    """Worst stack depth from ``root`` over the GCC call graphs (no recursion in the firmware)."""
    frame: dict[str, int] = {}
    edges: dict[str, set[str]] = {}
    for path in ci_files:
        text = path.read_text()
        for title, label in re.findall(r'node: \{ title: "([^"]+)" label: "([^"]+)"', text):
            m = re.search(r"\\n(\d+) bytes", label)
            if m:
                frame[title] = int(m.group(1))
        for src, dst in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
            edges.setdefault(src, set()).add(dst)
    unknown: set[str] = set()

    def depth(node: str, path: tuple[str, ...]) -> int:
        if node in path:
            raise ValueError(f"recursion through {node}")
        if node not in frame:
            unknown.add(node)
        return frame.get(node, 0) + max((depth(c, path + (node,)) for c in edges.get(node, ())), default=0)

    return depth(root, ()), tuple(sorted(unknown))


def arm_report(bundle: str | Path, cpu: str) -> ArmReport:
    """Run ``make <cpu>`` (cortex-m4 or cortex-m0plus) in ``bundle`` and summarise it."""
    bundle = Path(bundle)
    subprocess.run(["make", "-C", str(bundle), "-s", cpu], check=True, capture_output=True, text=True)
    build = bundle / "build" / cpu
    size = subprocess.run(
        ["arm-none-eabi-size", *(str(p) for p in sorted(build.glob("*.o")))], check=True, capture_output=True, text=True
    ).stdout
    rows = {Path(line.split()[5]).stem: tuple(int(v) for v in line.split()[:3]) for line in size.splitlines()[1:]}
    core = [rows[name] for name in CORE_OBJECTS]
    nm = subprocess.run(["arm-none-eabi-nm", "-u", str(build / "flexctl_all.o")], check=True, capture_output=True, text=True)
    undefined = tuple(line.split()[-1] for line in nm.stdout.splitlines() if line.strip())
    depth, unknown = stack_depth(sorted(build.glob("*.ci")), "flexctl_step")
    return ArmReport(
        cpu,
        sum(r[0] for r in core),
        sum(r[1] for r in core),
        sum(r[2] for r in core),
        *rows["flexctl_all"],
        depth,
        unknown,
        undefined,
        tuple(s for s in undefined if FORBIDDEN_SYMBOLS.match(s)),
    )
