"""Mode shapes: tabulated eigenvalues, closed-form frequency equations, boundary conditions, orthogonality."""

import numpy as np
import pytest
from scipy.integrate import simpson

from flexsim.modes import eigenvalues, mode_set
from flexsim.params import BeamParams

XI = np.linspace(0.0, 1.0, 4001)


def test_clamped_free_matches_tabulated_values_and_asymptote():
    betas = eigenvalues(0.0, 0.0, 8, "clamped")
    np.testing.assert_allclose(betas[:5], [1.8751041, 4.6940911, 7.8547574, 10.9955407, 14.1371684], atol=2e-7)
    assert betas[7] == pytest.approx(15 * np.pi / 2, abs=1e-9)  # (2n - 1) pi / 2


def test_pinned_free_without_hub_inertia_solves_tan_equals_tanh():
    betas = eigenvalues(0.0, 0.0, 8, "pinned")
    np.testing.assert_allclose(np.tan(betas), np.tanh(betas), atol=1e-9)
    np.testing.assert_allclose(betas[:3], [3.9266023, 7.0685828, 10.2101761], atol=2e-7)
    assert betas[7] == pytest.approx(33 * np.pi / 4, abs=1e-9)  # (4n + 1) pi / 4


def test_clamped_tip_mass_solves_closed_form_frequency_equation():
    p = BeamParams(length_m=0.8)
    mu = p.tip_mass_ratio
    b = eigenvalues(p.hub_inertia_ratio, mu, 6, "clamped")
    residual = 1 + np.cos(b) * np.cosh(b) + mu * b * (np.cos(b) * np.sinh(b) - np.sin(b) * np.cosh(b))
    np.testing.assert_allclose(residual / np.cosh(b) / (1 + mu * b), 0.0, atol=1e-10)


def _unscaled_determinant(beta, a, mu):
    """Hub-inertia/tip-mass boundary determinant in the textbook cosh/sinh/cos/sin basis."""
    b = beta
    def d(k, x):  # k-th xi-derivative of [cosh, sinh, cos, sin] at x
        ch, sh, c, s = np.cosh(b * x), np.sinh(b * x), np.cos(b * x), np.sin(b * x)
        table = [[ch, sh, c, s], [sh, ch, -s, c], [ch, sh, -c, -s], [sh, ch, s, -c]]
        return b**k * np.array(table[k])
    rows = [d(0, 0), d(2, 0) + b**4 * a * d(1, 0), d(2, 1), d(3, 1) + b**4 * mu * d(0, 1)]
    return np.linalg.det(np.array(rows))


@pytest.mark.parametrize("length_m", [0.2, 0.8, 2.0])
def test_pinned_roots_are_sign_changes_of_the_textbook_determinant(length_m):
    p = BeamParams(length_m=length_m)
    a, mu = p.hub_inertia_ratio, p.tip_mass_ratio
    for beta in eigenvalues(a, mu, 3, "pinned"):
        assert _unscaled_determinant(beta * (1 - 1e-7), a, mu) * _unscaled_determinant(beta * (1 + 1e-7), a, mu) < 0


@pytest.mark.parametrize("basis", ["pinned", "clamped"])
@pytest.mark.parametrize("length_m", [0.2, 1.2, 2.0])
def test_shapes_satisfy_boundary_conditions_and_the_beam_equation(basis, length_m):
    p = BeamParams(length_m=length_m)
    modes = mode_set(p, basis, 8)
    a, mu, b4 = p.hub_inertia_ratio, p.tip_mass_ratio, modes.betas**4
    v = [modes.values(XI, k) for k in range(4)]
    scale = np.max(np.abs(v[3]), axis=1)  # the largest derivative sets the round-off scale
    assert np.all(np.abs(v[0][:, 0]) < 1e-9 * scale)
    root = v[1][:, 0] if basis == "clamped" else v[2][:, 0] + b4 * a * v[1][:, 0]
    assert np.all(np.abs(root) < 1e-9 * scale * (1 + b4 * a / modes.betas))
    assert np.all(np.abs(v[2][:, -1]) < 1e-9 * scale)
    assert np.all(np.abs(v[3][:, -1] + b4 * mu * v[0][:, -1]) < 1e-9 * scale * (1 + mu * modes.betas))
    # derivatives are consistent with finite differences of the lower derivative, and psi'''' = beta^4 psi
    h = XI[1] - XI[0]
    for k in range(3):
        fd = np.gradient(v[k], h, axis=1)[:, 2:-2]
        np.testing.assert_allclose(fd, v[k + 1][:, 2:-2], atol=2e-4 * scale[:, None].max())
    fourth = np.gradient(v[3], h, axis=1)[:, 2:-2]
    np.testing.assert_allclose(fourth, b4[:, None] * v[0][:, 2:-2], atol=2e-4 * np.max(b4))


@pytest.mark.parametrize("basis", ["pinned", "clamped"])
def test_normalisation_and_sign(basis):
    modes = mode_set(BeamParams(length_m=0.8), basis, 8)
    shapes = modes.values(XI)
    np.testing.assert_allclose(simpson(shapes**2, x=XI), 1.0, rtol=1e-8)
    assert np.all(shapes[:, -1] >= 0.0)
    np.testing.assert_allclose(np.diag(modes.gram()), 1.0, rtol=1e-12)


def test_pinned_modes_are_orthogonal_in_the_full_kinetic_energy_including_rigid_rotation():
    p = BeamParams(length_m=1.4)
    L, rho_a, j0, m = p.length_m, p.mass_per_length_kgm, p.hub_inertia_kgm2, p.tip_mass_kg
    modes = mode_set(p, "pinned", 6)
    psi = modes.values(XI)
    slope, tip = modes.values(0.0, 1)[:, 0] / L, psi[:, -1]
    mass = j0 * np.outer(slope, slope) + rho_a * L * simpson(psi[:, None, :] * psi[None, :, :], x=XI) + m * np.outer(tip, tip)
    off = mass - np.diag(np.diag(mass))
    assert np.max(np.abs(off)) < 1e-8 * np.max(np.diag(mass))
    with_rigid = j0 * slope + rho_a * L**2 * simpson(XI * psi, x=XI) + m * L * tip
    assert np.max(np.abs(with_rigid)) < 1e-8 * np.sqrt(p.rigid_inertia_kgm2 * np.max(np.diag(mass)))


def test_first_frequency_spans_five_to_half_hertz():
    f_short = mode_set(BeamParams(length_m=0.2), "pinned", 1).frequencies_rad_s[0] / (2 * np.pi)
    f_long = mode_set(BeamParams(length_m=2.0), "pinned", 1).frequencies_rad_s[0] / (2 * np.pi)
    assert 4.5 < f_short < 5.5 and 0.45 < f_long < 0.55


def test_many_modes_stay_finite_and_approach_the_clamped_pinned_asymptote():
    betas = eigenvalues(BeamParams(length_m=0.2).hub_inertia_ratio, 1.0, 30, "pinned")
    assert np.all(np.diff(betas) > 2.5) and np.diff(betas)[-1] == pytest.approx(np.pi, abs=1e-3)
    # for high modes the hub inertia acts as a clamp and the tip mass as a pin: tan b = tanh b, b -> (k + 1/4) pi
    assert betas[-1] / np.pi % 1.0 == pytest.approx(0.25, abs=0.005)
    values = mode_set(BeamParams(length_m=0.2), "pinned", 8).values(XI, 3)
    assert np.all(np.isfinite(values))


def test_bad_arguments():
    modes = mode_set(BeamParams(), "pinned")
    with pytest.raises(ValueError, match="xi"):
        modes.values(1.5)
    with pytest.raises(ValueError, match="derivative"):
        modes.values(0.5, 4)
    with pytest.raises(ValueError, match="basis"):
        mode_set(BeamParams(), "free")
