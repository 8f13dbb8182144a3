"""libm's ``tanh`` over a float64 array: the function ``math.tanh`` calls, without a Python call per element.

``np.tanh`` is numpy's own approximation (on this host it differs from libm's in the last bit for some 40 % of
inputs), so a loop that must equal ``math.tanh`` bit for bit (``BatchedLoop``'s output neuron, as
``FloatController``) calls libm's. ``tanh_into`` runs a four-line C loop over the array, compiled once per
machine with the host C compiler (no ``-ffast-math``, so each element is one call of libm's scalar ``tanh`` — the
very symbol the Python process's ``math`` module uses) and cached beside the C controller's builds
(``firmware_model.c_controller.default_build_root``). The library is used only when it equals ``math.tanh`` on
``PROBES`` probes; without a compiler, or when it does not, ``tanh_into`` falls back to ``math.tanh`` element by
element (same numbers, several times slower).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import math
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np

from firmware_model.build_cache import build_once
from firmware_model.c_controller import default_build_root

SOURCE = """#include <math.h>
#include <stddef.h>

void flexlink_tanh_array(const double *x, double *y, size_t n) { for (size_t i = 0; i < n; i++) y[i] = tanh(x[i]); }
"""
CFLAGS = ("-O2", "-fPIC", "-shared", "-fno-fast-math")
LIBRARY = "libflexlink_tanh.so"
PROBES = 4096
"""Inputs the compiled loop must give ``math.tanh``'s bits on before it is used (spread over [-25, 25], where
libm's ``tanh`` changes method at 2**-55, 1 and 22, plus signed zeros, infinities and NaN)."""


def _probe_inputs() -> np.ndarray:
    rng = np.random.default_rng(0)
    spread = np.concatenate([rng.uniform(-25.0, 25.0, PROBES // 2),
                             rng.standard_normal(PROBES // 2) * np.exp(rng.uniform(-40.0, 2.0, PROBES // 2))])
    return np.concatenate([spread, [0.0, -0.0, 1.0, -1.0, 22.0, -22.0, 2.0**-55, np.inf, -np.inf, np.nan]])


def _build(directory: Path, cc: str) -> None:
    directory.mkdir(parents=True)
    (directory / "tanh.c").write_text(SOURCE)
    subprocess.run([cc, *CFLAGS, "-o", str(directory / LIBRARY), str(directory / "tanh.c"), "-lm"],
                   check=True, capture_output=True, timeout=60)


@functools.lru_cache(maxsize=1)
def compiled_tanh(cc: str = "gcc") -> Callable[[int, int, int], None] | None:
    """The compiled ``flexlink_tanh_array(x, y, n)`` (built now unless cached), or None: no compiler ``cc``, the
    build failed, or the loop is not ``math.tanh`` bit for bit on the probes."""
    if shutil.which(cc) is None:
        return None
    digest = hashlib.sha256("\0".join((SOURCE, cc, *CFLAGS)).encode()).hexdigest()[:16]
    out = default_build_root() / f"libm-tanh-{digest}"
    try:
        path = build_once(out, LIBRARY, lambda directory: _build(directory, cc))
    except (OSError, subprocess.SubprocessError):
        path = out / LIBRARY  # another process may have built it meanwhile
        if not path.exists():
            return None
    try:
        function = ctypes.CDLL(str(path)).flexlink_tanh_array
    except (OSError, AttributeError):  # not loadable here (another machine's build in a shared cache)
        return None
    function.restype = None
    function.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t)
    probes = _probe_inputs()
    result = np.empty_like(probes)
    function(probes.ctypes.data, result.ctypes.data, probes.size)
    expected = np.array([math.tanh(v) for v in probes.tolist()])
    if result.tobytes() != expected.tobytes():
        return None
    return function


def tanh_into(x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out[i] = math.tanh(x[i])`` bit for bit; ``x`` and ``out`` contiguous float64 of one size; returns ``out``."""
    if x.dtype != np.float64 or out.dtype != np.float64 or x.size != out.size or not (
            x.flags.c_contiguous and out.flags.c_contiguous):
        raise ValueError("tanh_into: x and out must be contiguous float64 arrays of one size")
    function = compiled_tanh()
    if function is None:
        out[...] = np.fromiter(map(math.tanh, x.ravel().tolist()), float, count=x.size).reshape(out.shape)
    else:
        function(x.ctypes.data, out.ctypes.data, x.size)
    return out
