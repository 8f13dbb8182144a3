"""Plant changes during a run: a payload, a stiffness, a friction, a torque constant or a gauge gain that moves.

A ``PlantChange`` sets one or more plant fields (``CHANGE_FIELDS``: beam fields such as the tip mass, Young's
modulus (EI) and the hub friction; the actuator's ``torque_constant_scale``; the gauges' ``gauge_gain_scale``) to
new values at plant time ``at_s`` [s], as a step (``ramp_s = 0``) or as a linear ramp over ``ramp_s`` [s] from the
value in force at ``at_s``. ``plant_events`` turns a run's changes into the timeline the plant applies: one
``PlantEvent`` per step, a ramp as ``ceil(ramp_s / RAMP_STEP_S)`` equal steps (0.25 s each) but at most
``MAX_RAMP_STEPS`` (100: a longer ramp takes longer steps, e.g. 1.6 s over 160 s), each holding the full new value
of every field it moves (a model rebuild costs ~10 ms). Two changes of one field must not overlap in time.

When the beam changes, the modal model is rebuilt (``flexsim.model.build_model`` with the new ``BeamParams``) and
the state is carried across with ``map_state``: the arm's displacement field ``y(xi) = L xi theta + sum_n
psi_n(xi) phi_n`` [m] (rigid rotation plus deflection) and its rate are fitted by the new coordinates (least
squares over ``0 <= xi <= 1``) under the constraint that the hub angle and the hub rate stay exactly what they
were. The pinned mode shapes depend only on the hub-inertia and tip-mass ratios, so a change of EI (or of
friction) maps the state identically: only the dynamics change, and the kinetic energy is continuous. A tip-mass
change changes the shapes; the fit keeps the displacement (so the tip angle and the strain) continuous up to its
residual, which shrinks with the number of modes (``tests/flexsim/test_plant_change.py``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from flexsim.model import FlexibleLinkModel
from flexsim.validate import check_range

CHANGE_FIELDS: dict[str, tuple[str, float, float]] = {
    "tip_mass_kg": ("beam", 0.0, 10.0),
    "youngs_modulus_pa": ("beam", 1e6, 1e12),
    "hub_friction_nms": ("beam", 0.0, 1e3),
    "coulomb_friction_nm": ("beam", 0.0, 1e3),
    "static_friction_nm": ("beam", 0.0, 1e3),
    "modal_damping": ("beam", 0.0, 1.0),
    "torque_constant_scale": ("actuator", 0.5, 2.0),
    "gauge_gain_scale": ("gauge", 0.5, 2.0),
}
"""The fields a plant change may set: where each lives (beam, actuator, gauge) and its allowed range."""

RAMP_STEP_S = 0.25
"""Time [s] between two steps of a ramp (unless that makes more than ``MAX_RAMP_STEPS``)."""

MAX_RAMP_STEPS = 100
"""Most steps of one ramp (each rebuilds the model when it moves a beam field)."""

MAX_TIME_S = 1e5
"""Largest ``at_s`` and ``ramp_s`` [s] (the longest run)."""

_QUADRATURE_POINTS = 200
_XI_NODES, _XI_WEIGHTS = np.polynomial.legendre.leggauss(_QUADRATURE_POINTS)
_XI_NODES = 0.5 * (_XI_NODES + 1.0)
_XI_WEIGHTS = 0.5 * _XI_WEIGHTS


@dataclass(frozen=True)
class PlantChange:
    """New values for plant fields from ``at_s`` [s] on, reached at ``at_s + ramp_s`` (a step when ``ramp_s = 0``).

    values: ``(field, value)`` pairs, each field a key of ``CHANGE_FIELDS`` (SI units, as the field is named).
    """

    at_s: float
    values: tuple[tuple[str, float], ...]
    ramp_s: float = 0.0

    def __post_init__(self) -> None:
        check_range("PlantChange", "at_s", self.at_s, 0.0, MAX_TIME_S)
        check_range("PlantChange", "ramp_s", self.ramp_s, 0.0, MAX_TIME_S)
        if not self.values:
            raise ValueError(f"PlantChange at {self.at_s:g} s sets no field; allowed: {', '.join(CHANGE_FIELDS)}")
        names = [name for name, _ in self.values]
        if len(set(names)) != len(names):
            raise ValueError(f"PlantChange at {self.at_s:g} s names a field twice ({', '.join(names)})")
        for name, value in self.values:
            if name not in CHANGE_FIELDS:
                raise ValueError(f"PlantChange.{name} is not a field a plant change can set; allowed: "
                                 f"{', '.join(CHANGE_FIELDS)}")
            _, low, high = CHANGE_FIELDS[name]
            check_range("PlantChange", name, value, low, high)

    @classmethod
    def of(cls, at_s: float, values: Mapping[str, float], ramp_s: float = 0.0) -> PlantChange:
        """A change from a ``{field: value}`` mapping (kept in the mapping's order)."""
        return cls(at_s, tuple((name, value) for name, value in values.items()), ramp_s)

    @property
    def end_s(self) -> float:
        """When the new values are reached [s]."""
        return self.at_s + self.ramp_s

    def as_dict(self) -> dict[str, float]:
        """``{"at_s": .., "ramp_s": .., field: value, ...}`` (the scenario table's form)."""
        return {"at_s": self.at_s, "ramp_s": self.ramp_s, **dict(self.values)}


@dataclass(frozen=True)
class PlantEvent:
    """One step of the plant-change timeline: from ``time_s`` [s] on, ``values`` hold (``(field, value)`` pairs).

    change: the index of the ``PlantChange`` it belongs to; final: the last step of that change.
    """

    time_s: float
    values: tuple[tuple[str, float], ...]
    change: int
    final: bool


def plant_events(changes: tuple[PlantChange, ...], initial: Mapping[str, float]) -> tuple[PlantEvent, ...]:
    """The timeline of ``changes`` (sorted by time) from the ``initial`` values of every ``CHANGE_FIELDS`` key.

    A ramp starts from the value its fields hold at its ``at_s`` and moves linearly in
    ``min(ceil(ramp_s / RAMP_STEP_S), MAX_RAMP_STEPS)`` equal steps, the first one step after ``at_s``. ``ValueError`` when two
    changes of one field overlap (``at_s`` of the later one before the ``end_s`` of the earlier one).
    """
    missing = sorted(set(CHANGE_FIELDS) - set(initial))
    if missing:
        raise ValueError(f"plant_events: no initial value for {', '.join(missing)}")
    order = sorted(range(len(changes)), key=lambda i: changes[i].at_s)
    busy_until: dict[str, tuple[float, int]] = {}
    for i in order:
        for name, _ in changes[i].values:
            if name in busy_until and changes[i].at_s < busy_until[name][0]:
                raise ValueError(f"plant_change[{i}] sets {name} at {changes[i].at_s:g} s while plant_change"
                                 f"[{busy_until[name][1]}] still ramps it (until {busy_until[name][0]:g} s); "
                                 "allowed: changes of one field one after the other")
            busy_until[name] = (changes[i].end_s, i)
    current = dict(initial)
    events: list[PlantEvent] = []
    for i in order:
        change = changes[i]
        start = {name: float(current[name]) for name, _ in change.values}
        steps = min(max(1, math.ceil(change.ramp_s / RAMP_STEP_S - 1e-9)), MAX_RAMP_STEPS) if change.ramp_s > 0.0 else 1
        for k in range(1, steps + 1):
            fraction = k / steps
            values = tuple((name, target if k == steps else start[name] + fraction * (target - start[name]))
                           for name, target in change.values)
            events.append(PlantEvent(change.at_s + fraction * change.ramp_s if change.ramp_s > 0.0 else change.at_s,
                                     values, i, k == steps))
        current.update(dict(change.values))
    return tuple(sorted(events, key=lambda e: e.time_s))


def _same_shapes(old: FlexibleLinkModel, new: FlexibleLinkModel) -> bool:
    return (np.array_equal(old.modes.betas, new.modes.betas)
            and np.array_equal(old.modes.coefficients, new.modes.coefficients)
            and np.array_equal(old.hub_row, new.hub_row))


def _shape_basis(model: FlexibleLinkModel) -> np.ndarray:
    """The displacement ``y(xi) = L xi theta + sum psi_n(xi) phi_n`` [m] per coordinate, at the quadrature nodes:
    shape (N + 1, nodes)."""
    return np.vstack((model.params.length_m * _XI_NODES, model.modes.values(_XI_NODES)))


def coordinate_map(old: FlexibleLinkModel, new: FlexibleLinkModel) -> np.ndarray:
    """``T`` with ``q_new = T q_old`` (``q = [theta, phi_1..phi_N]``; module docstring).

    The least-squares fit of the old displacement field ``y(xi)`` by the new coordinates, with the hub angle
    (``hub_row @ q``) held exactly: the equality-constrained normal equations
    ``[[G, h], [h^T, 0]] [T; mu] = [C; h_old^T]``, ``G = int b_new b_new^T``, ``C = int b_new b_old^T`` (Gauss-Legendre,
    200 points over 0..1). The identity when the shapes (and the hub row) are the same.
    """
    if old.modes.n_modes != new.modes.n_modes or old.fidelity != new.fidelity or old.basis != new.basis:
        raise ValueError("coordinate_map: the models differ in modes, fidelity or basis; a plant change keeps them")
    size = old.modes.n_modes + 1
    if _same_shapes(old, new):
        return np.eye(size)
    b_old, b_new = _shape_basis(old), _shape_basis(new)
    kkt = np.zeros((size + 1, size + 1))
    kkt[:size, :size] = (b_new * _XI_WEIGHTS) @ b_new.T
    kkt[:size, size] = kkt[size, :size] = new.hub_row
    rhs = np.vstack(((b_new * _XI_WEIGHTS) @ b_old.T, old.hub_row[None, :]))
    return np.linalg.solve(kkt, rhs)[:size]


def map_state(old: FlexibleLinkModel, new: FlexibleLinkModel, state: np.ndarray) -> np.ndarray:
    """``state`` of ``old`` carried to ``new`` (module docstring): hub angle and rate kept, displacement projected.

    State layout of ``flexsim.model``: ``[theta, phi_1..phi_N, theta', phi_1'..phi_N']``; positions and rates
    go through the same ``coordinate_map``.
    """
    size = old.modes.n_modes + 1
    if state.shape != (2 * size,):
        raise ValueError(f"map_state: state has shape {state.shape}; expected ({2 * size},)")
    t = coordinate_map(old, new)
    return np.concatenate((t @ state[:size], t @ state[size:]))
