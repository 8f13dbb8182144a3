"""libm's tanh over an array: math.tanh's bits, compiled or element by element."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from hil.studies import libm_tanh
from hil.studies.libm_tanh import compiled_tanh, tanh_into


def _inputs() -> np.ndarray:
    rng = np.random.default_rng(11)
    return np.concatenate([rng.standard_normal(5000) * 0.7, rng.uniform(-30.0, 30.0, 2000),
                           rng.standard_normal(1000) * 1e-17, [0.0, -0.0, 1e300, -np.inf]])


@pytest.mark.parametrize("compiled", [True, False])
def test_tanh_into_gives_math_tanh_bit_for_bit(monkeypatch, compiled):
    if not compiled:
        monkeypatch.setattr(libm_tanh, "compiled_tanh", lambda: None)
    x = _inputs()
    out = tanh_into(x, np.empty_like(x))
    assert out.tobytes() == np.array([math.tanh(v) for v in x.tolist()]).tobytes()
    assert np.any(np.tanh(x) != out)  # numpy's own tanh is not libm's: why the module exists


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
def test_with_a_compiler_the_compiled_loop_is_used():
    assert compiled_tanh() is not None


def test_arrays_of_other_layouts_are_refused():
    x = np.zeros(10)
    with pytest.raises(ValueError, match="contiguous float64"):
        tanh_into(x[::2], np.empty(5))
    with pytest.raises(ValueError, match="contiguous float64"):
        tanh_into(x, np.empty(9))
