"""Continuous-time linear state-space model ``x' = A x + B u``, ``y = C x + D u``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StateSpace:
    """A continuous-time LTI model with named states, inputs and outputs (SI units).

    a, b, c, d: the system matrices, shapes (n, n), (n, m), (p, n), (p, m).
    state_names, input_names, output_names: labels with units, e.g. ``"hub_angle_rad"``.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]

    def __post_init__(self) -> None:
        n, m, p = self.a.shape[0], self.b.shape[1], self.c.shape[0]
        expected = {"a": (n, n), "b": (n, m), "c": (p, n), "d": (p, m)}
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"StateSpace.{name} has shape {getattr(self, name).shape}; expected {shape}")
        for name, labels, size in (
            ("state_names", self.state_names, n),
            ("input_names", self.input_names, m),
            ("output_names", self.output_names, p),
        ):
            if len(labels) != size:
                raise ValueError(f"StateSpace.{name} has {len(labels)} labels; expected {size}")

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.a.shape[0]

    def output_index(self, name: str) -> int:
        """Row of ``c`` for the output called ``name`` (``ValueError`` naming the choices)."""
        if name not in self.output_names:
            raise ValueError(f"unknown output {name!r}; outputs are {', '.join(self.output_names)}")
        return self.output_names.index(name)

    def output(self, x: np.ndarray, u: np.ndarray | float) -> np.ndarray:
        """All outputs ``C x + D u`` for state ``x`` and input ``u``."""
        return self.c @ x + self.d @ np.atleast_1d(u)
