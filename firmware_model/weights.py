"""Network weights of the 9-8-1 controller: seeded initialisation, save and load.

Layout (float64, the reference values that the fixed-point firmware quantises):
  hidden: shape (H, NETWORK_INPUTS + 1); column ``NETWORK_INPUTS`` is the bias.
  output: shape (H + 1,); element ``H`` is the bias.
Files are ``.npz`` with arrays ``hidden`` and ``output``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_model.config import NETWORK_INPUTS, ControllerConfig


@dataclass
class Weights:
    """Hidden-layer and output-layer weights, biases included (see module docstring)."""

    hidden: np.ndarray
    output: np.ndarray

    def __post_init__(self) -> None:
        self.hidden = np.array(self.hidden, dtype=np.float64)
        self.output = np.array(self.output, dtype=np.float64)
        h = self.hidden.shape[0]
        if self.hidden.ndim != 2 or self.hidden.shape[1] != NETWORK_INPUTS + 1:
            raise ValueError(f"Weights.hidden has shape {self.hidden.shape}; expected (H, {NETWORK_INPUTS + 1})")
        if self.output.shape != (h + 1,):
            raise ValueError(f"Weights.output has shape {self.output.shape}; expected ({h + 1},)")
        if not (np.all(np.isfinite(self.hidden)) and np.all(np.isfinite(self.output))):
            raise ValueError("Weights contain non-finite values")

    @property
    def hidden_units(self) -> int:
        """H, the number of hidden units."""
        return self.hidden.shape[0]

    def copy(self) -> Weights:
        """An independent copy."""
        return Weights(self.hidden.copy(), self.output.copy())

    def save(self, path: str | Path) -> None:
        """Write the weights to an ``.npz`` file."""
        np.savez(Path(path), hidden=self.hidden, output=self.output)

    @classmethod
    def load(cls, path: str | Path) -> Weights:
        """Read weights written by ``save``."""
        with np.load(Path(path)) as data:
            return cls(data["hidden"], data["output"])


def initial_weights(config: ControllerConfig) -> Weights:
    """Uniform weights in +-``config.init_weight_scale`` from ``config.weight_seed``."""
    rng = np.random.default_rng(config.weight_seed)
    scale = config.init_weight_scale
    hidden = rng.uniform(-scale, scale, size=(config.hidden_units, NETWORK_INPUTS + 1))
    output = rng.uniform(-scale, scale, size=config.hidden_units + 1)
    return Weights(hidden, output)
