"""FEM (Hermite beam elements, inertial frame) against the exact assumed-modes model.

The modal model uses 24 pinned (system) modes: the collocated hub zeros converge with a few modes,
the non-collocated tip zeros need about 16 for 0.1 % on the second pair (8 modes: 0.17 % off).
"""

import numpy as np
import pytest

from flexsim.analysis import hub_zeros, system_frequencies_hz, tip_zeros
from flexsim.fem import build_fem, hub_zeros_squared, natural_frequencies_hz, tip_zeros_squared
from flexsim.model import build_model
from flexsim.params import BeamParams

LENGTHS_M = (0.2, 0.5, 0.8, 1.2, 1.6, 2.0)
MODAL_MODES = 24


def _squared(zeros):
    """Distinct s^2 of +-pairs, sorted by magnitude."""
    upper = zeros[(zeros.real > 1e-9 * np.abs(zeros)) | ((np.abs(zeros.real) <= 1e-9 * np.abs(zeros)) & (zeros.imag > 0))]
    lam = upper**2
    return lam[np.argsort(np.abs(lam))]


@pytest.mark.parametrize("length_m", LENGTHS_M)
def test_first_four_natural_frequencies_agree(length_m):
    p = BeamParams(length_m=length_m)
    np.testing.assert_allclose(natural_frequencies_hz(build_fem(p, 40), 4), system_frequencies_hz(p, 4), rtol=1e-3)


@pytest.mark.parametrize("length_m", LENGTHS_M)
def test_tip_and_hub_zeros_agree(length_m):
    p = BeamParams(length_m=length_m)
    fem = build_fem(p, 40)
    model = build_model(p, n_modes=MODAL_MODES)
    fem_tip, modal_tip = tip_zeros_squared(fem)[:2], _squared(tip_zeros(model))[:2]
    assert np.all(fem_tip.real > 0)  # both find real-axis (non-minimum-phase) pairs
    np.testing.assert_allclose(fem_tip.real, modal_tip.real, rtol=1e-3)
    fem_hub, modal_hub = hub_zeros_squared(fem)[:3], _squared(hub_zeros(model))[:3]
    assert np.all(fem_hub.real < 0)  # collocated: j-omega pairs
    np.testing.assert_allclose(fem_hub.real, modal_hub.real, rtol=1e-3)


@pytest.mark.parametrize("length_m", [0.4, 1.4])
def test_frequency_responses_agree(length_m):
    p = BeamParams(length_m=length_m)
    fem = build_fem(p, 60)
    ss = build_model(p, n_modes=MODAL_MODES).ss
    size = ss.n_states // 2
    for omega in (0.3, 3.0, 30.0):
        s2 = -(omega**2)
        x = np.linalg.solve(fem.stiffness_matrix + s2 * fem.mass_matrix, fem.input_vector)
        modal = ss.c[:2] @ np.linalg.solve(1j * omega * np.eye(ss.n_states) - ss.a, ss.b[:, 0])
        np.testing.assert_allclose([fem.hub_row @ x, fem.tip_row @ x], modal.real, rtol=1e-3)
        assert np.all(np.abs(modal.imag) < 1e-9 * np.abs(modal.real))


def test_mesh_convergence():
    p = BeamParams(length_m=1.2)
    coarse, fine = natural_frequencies_hz(build_fem(p, 40), 4), natural_frequencies_hz(build_fem(p, 80), 4)
    assert np.all(coarse >= fine * (1 - 1e-12))  # consistent mass: frequencies converge from above
    np.testing.assert_allclose(coarse, fine, rtol=1e-5)


def test_too_few_elements_refused():
    with pytest.raises(ValueError, match="n_elements"):
        build_fem(BeamParams(), 10)
