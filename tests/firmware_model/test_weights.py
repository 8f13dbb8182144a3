"""Weights: shape and finiteness checks, seeded initialisation, save/load round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from firmware_model.config import ControllerConfig
from firmware_model.weights import Weights, initial_weights


def test_shapes_and_finiteness_are_checked() -> None:
    with pytest.raises(ValueError, match=r"hidden has shape \(8, 9\); expected \(H, 10\)"):
        Weights(np.zeros((8, 9)), np.zeros(9))
    with pytest.raises(ValueError, match=r"output has shape \(8,\); expected \(9,\)"):
        Weights(np.zeros((8, 10)), np.zeros(8))
    bad = np.zeros((8, 10))
    bad[1, 1] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        Weights(bad, np.zeros(9))


def test_initial_weights_are_seeded_uniform_in_scale() -> None:
    config = ControllerConfig(hidden_units=6, init_weight_scale=0.3, weight_seed=11)
    a, b = initial_weights(config), initial_weights(config)
    assert a.hidden.shape == (6, 10) and a.output.shape == (7,)
    assert np.array_equal(a.hidden, b.hidden) and np.array_equal(a.output, b.output)
    assert np.max(np.abs(a.hidden)) <= 0.3 and np.max(np.abs(a.output)) <= 0.3
    assert np.std(a.hidden) == pytest.approx(0.3 / np.sqrt(3), rel=0.3)  # uniform(-s, s) has std s/sqrt(3)
    other = initial_weights(ControllerConfig(hidden_units=6, init_weight_scale=0.3, weight_seed=12))
    assert not np.array_equal(a.hidden, other.hidden)


def test_copy_is_independent_and_save_load_round_trips(tmp_path: Path) -> None:
    w = initial_weights(ControllerConfig())
    c = w.copy()
    c.hidden[0, 0] += 1.0
    assert w.hidden[0, 0] != c.hidden[0, 0]
    path = tmp_path / "weights.npz"
    w.save(path)
    loaded = Weights.load(path)
    assert np.array_equal(loaded.hidden, w.hidden) and np.array_equal(loaded.output, w.output)
    assert loaded.hidden_units == 8
