"""Builds cached by their inputs: one directory per digest, filled beside it and renamed into place.

A build writes into ``<out>.tmp`` and only a finished one is renamed to ``out``, so an
interrupted build never leaves a directory that looks complete.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path

from firmware_model.c_params import config_to_dict
from firmware_model.config import ControllerConfig


def inputs_digest(sources: Path, config: ControllerConfig, extra: Iterable[str]) -> str:
    """16 hex digits of SHA-256 over every file under ``sources`` (path relative to it, and bytes; the
    board layers in ``board/`` too), the configuration and the ``extra`` strings (flags, tool versions)."""
    key = hashlib.sha256()
    for src in sorted(sources.rglob("*")):
        if src.is_file() and "__pycache__" not in src.parts:
            key.update(src.relative_to(sources).as_posix().encode() + src.read_bytes())
    key.update(json.dumps(config_to_dict(config), sort_keys=True).encode())
    key.update("".join(extra).encode())
    return key.hexdigest()[:16]


def build_once(out: Path, product: str, build: Callable[[Path], None]) -> Path:
    """``out / product`` when it exists; else ``build(tmp)`` into ``<out>.tmp``, renamed to ``out``."""
    if (out / product).exists():
        return out / product
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    build(tmp)
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out / product
