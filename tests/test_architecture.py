"""The dependency rules, counted on every import (absolute and relative, module level and inside functions).

- Packages: flexsim and firmware_model never import each other or hil.
- Rooms of hil: ``can`` and ``core`` import no other room; ``nodes`` uses ``can`` and ``core``;
  ``logs`` uses those and ``nodes`` (replay re-runs the controller node); ``rig`` uses all four;
  ``studies`` uses only ``core``; nothing but ``hil/__main__.py`` imports ``cli``.
- Tests mirror the layout: one directory per package or room, and ``tests/benchmarks`` for the scripts.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"flexsim": {"firmware_model", "hil"}, "firmware_model": {"flexsim", "hil"}}
ROOMS = ("can", "core", "nodes", "logs", "rig", "studies", "cli")
ALLOWED_ROOMS = {
    "can": set(),
    "core": set(),
    "nodes": {"can", "core"},
    "logs": {"can", "core", "nodes"},
    "rig": {"can", "core", "nodes", "logs"},
    "studies": {"core"},
    "cli": {"can", "core", "nodes", "logs", "rig", "studies"},
}


def module_name(path: Path) -> str:
    """Dotted module name of a file under ROOT (``hil/can/__init__.py`` -> ``hil.can``)."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> set[str]:
    """Every module ``path`` imports, relative imports resolved to absolute names."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def room_of(module: str) -> str | None:
    """The hil room of a dotted module name (``hil.can.e2e`` -> ``can``), None outside the rooms."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "hil" and parts[1] in ROOMS else None


def test_relative_imports_are_resolved() -> None:
    sample = ROOT / "hil" / "can" / "transport" / "broker.py"
    resolved = {m for m in imported_modules(sample) if m.startswith("hil.")}
    assert "hil.can.transport.wire" in resolved


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_does_not_import_forbidden_packages(package: str) -> None:
    offenders = {
        str(path.relative_to(ROOT)): sorted({m.split(".")[0] for m in imported_modules(path)} & FORBIDDEN[package])
        for path in (ROOT / package).rglob("*.py")
    }
    assert {path: bad for path, bad in offenders.items() if bad} == {}


@pytest.mark.parametrize("room", ROOMS)
def test_room_imports_only_the_rooms_below_it(room: str) -> None:
    offenders = {}
    for path in (ROOT / "hil" / room).rglob("*.py"):
        used = {room_of(m) for m in imported_modules(path)} - {None, room}
        if bad := used - ALLOWED_ROOMS[room]:
            offenders[str(path.relative_to(ROOT))] = sorted(bad)
    assert offenders == {}


def test_every_hil_module_lives_in_a_room() -> None:
    loose = sorted(p.name for p in (ROOT / "hil").glob("*.py") if p.name not in ("__init__.py", "__main__.py"))
    assert loose == []


def test_room_direction_has_no_cycle() -> None:
    seen: dict[str, int] = {}

    def depth(room: str, stack: tuple[str, ...] = ()) -> int:
        assert room not in stack, f"cycle {' -> '.join((*stack, room))}"
        if room not in seen:
            seen[room] = 1 + max((depth(r, (*stack, room)) for r in ALLOWED_ROOMS[room]), default=0)
        return seen[room]

    assert max(depth(room) for room in ROOMS) == depth("cli")


def room_members(room: str) -> list[str]:
    """The modules and subpackages a room holds (``hil/can`` -> ``contract``, ``e2e``, ..., ``transport``)."""
    folder = ROOT / "hil" / room
    modules = [p.stem for p in folder.glob("*.py") if p.name not in ("__init__.py", "__main__.py")]
    packages = [p.name for p in folder.iterdir() if (p / "__init__.py").is_file()]
    return sorted(modules + packages)


def declared_all(init: Path) -> list[str]:
    """The names in the module-level ``__all__ = [...]`` of ``init`` (read from its syntax tree, not imported)."""
    for node in ast.parse(init.read_text()).body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            return sorted(ast.literal_eval(node.value))
    return []


@pytest.mark.parametrize("room", [room for room in ROOMS if room != "cli"])
def test_each_room_names_every_module_it_holds(room: str) -> None:
    assert declared_all(ROOT / "hil" / room / "__init__.py") == room_members(room)


def test_room_members_finds_modules_and_subpackages() -> None:
    members = room_members("can")
    assert {"e2e", "protocol", "transport"} <= set(members) and "__init__" not in members


def test_tests_mirror_the_layout() -> None:
    expected = {"flexsim", "firmware_model", "benchmarks", *ROOMS}
    directories = {p.name for p in (ROOT / "tests").iterdir() if p.is_dir() and any(p.glob("test_*.py"))}
    assert directories == expected
    assert sorted(p.name for p in (ROOT / "tests").glob("test_*.py")) == ["test_architecture.py"]


def test_firmware_subpackages_name_their_public_surface() -> None:
    packages = [p for p in (ROOT / "firmware_model").iterdir() if (p / "__init__.py").exists()]
    assert [p.name for p in packages] == ["cortex_m"]
    assert all("__all__" in (p / "__init__.py").read_text() for p in packages)
