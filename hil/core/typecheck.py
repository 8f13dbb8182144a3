"""Type checks of plain values (a TOML/JSON table) against a dataclass's annotated field types.

``check_types("pass", PassCriteria, {"max_overshoot_pct": "x"})`` raises one ``ConfigError``
naming the key, the value and the type it needs, before the dataclass is built — so a scenario
file's mistake surfaces when the file is loaded, not when a criterion is first compared. Handled
annotations: ``float`` (an int is accepted, a bool is not), ``int``, ``bool``, ``str``,
``Literal[...]``, ``X | None``, unions, and ``tuple[X, ...]`` (a list in the file). Fields of
other types (nested dataclasses) are left to the dataclass itself.
"""

from __future__ import annotations

import types
import typing
from collections.abc import Mapping
from typing import Any

from hil.core.errors import ConfigError

_SCALARS: dict[type, str] = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}


def check_table(where: str, value: Any) -> dict[str, Any]:
    """``value`` if it is a table (dict), else a ``ConfigError`` (``[beam]`` given as ``beam = 5``)."""
    if not isinstance(value, dict):
        raise ConfigError(f"{where} = {value!r} must be a table ([{where.split()[-1]}] in TOML)")
    return value


def check_tables(where: str, value: Any) -> list[dict[str, Any]]:
    """``value`` if it is a list of tables (``[[fault]]`` in TOML), else a ``ConfigError``."""
    if not isinstance(value, list) or not all(isinstance(entry, dict) for entry in value):
        raise ConfigError(f"{where} = {value!r} must be a list of tables ([[{where.split()[-1]}]] in TOML)")
    return value


def check_types(where: str, cls: type, values: Mapping[str, Any]) -> None:
    """``ConfigError`` for the first ``values[key]`` that does not fit field ``key`` of dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    for key, value in values.items():
        hint = hints.get(key)
        if hint is None or not _checkable(hint):
            continue
        if not _fits(value, hint):
            raise ConfigError(f"{where}.{key} = {value!r} has the wrong type; it must be {_describe(hint)}")


def _checkable(hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return all(_checkable(arg) for arg in typing.get_args(hint))
    if origin is tuple:
        return _checkable(typing.get_args(hint)[0])
    return origin is typing.Literal or hint in _SCALARS or hint is type(None)


def _fits(value: Any, hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, arg) for arg in typing.get_args(hint))
    if origin is typing.Literal:
        return value in typing.get_args(hint)
    if origin is tuple:
        return isinstance(value, (list, tuple)) and all(_fits(v, typing.get_args(hint)[0]) for v in value)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    return isinstance(value, (int, float)) if hint is float else isinstance(value, hint)


def _describe(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(arg) for arg in typing.get_args(hint) if arg is not type(None))
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(hint))
    if origin is tuple:
        return f"a list of {_describe(typing.get_args(hint)[0]).removeprefix('a ').removeprefix('an ')}s"
    return _SCALARS.get(hint, str(hint))
