"""Model: Eq. 3 entry by entry, exact frequencies, rigid-body gain, quasi-static strain, damping, layout."""

import numpy as np
import pytest
from scipy.integrate import simpson

from flexsim.model import build_model
from flexsim.modes import mode_set
from flexsim.params import BeamParams

XI = np.linspace(0.0, 1.0, 4001)


def _transfer(ss, output, s):
    """G(s) = C_k (sI - A)^-1 B for one output."""
    row = ss.output_index(output)
    return (ss.c[row] @ np.linalg.solve(s * np.eye(ss.n_states) - ss.a, ss.b[:, 0])) + ss.d[row, 0]


@pytest.mark.parametrize("length_m", [0.4, 1.4])
def test_paper_fidelity_is_equation_3_as_printed(length_m):
    p = BeamParams(length_m=length_m)
    L, rho_a, j0, ei = p.length_m, p.mass_per_length_kgm, p.hub_inertia_kgm2, p.flexural_rigidity_nm2
    modes = mode_set(p, "pinned", 2)
    psi, d1, d2 = modes.values(XI), modes.values(0.0, 1)[:, 0], modes.values(XI, 2)
    N0 = j0 + rho_a * L**3 / 3 + p.tip_mass_kg * L**2
    N1, N2 = j0 * d1**2 + rho_a * L * simpson(psi**2, x=XI)
    A1, A2 = j0 * d1 + rho_a * L**2 * simpson(XI * psi, x=XI)
    K1, K2 = ei / L**3 * simpson(d2**2, x=XI)
    t1, t2 = d1 / L
    det = N0 * N1 * N2 - A1**2 * N2 - A2**2 * N1
    a_lower = np.array([
        [0, A1 * N2 * K1, A2 * N1 * K2],
        [0, A2**2 * K1 - N0 * N2 * K1, -A1 * A2 * K2],
        [0, -A1 * A2 * K1, A1**2 * K2 - N0 * N1 * K2],
    ]) / det
    b_lower = np.array([
        N1 * N2 - A1 * N2 * t1 - A2 * N1 * t2,
        N0 * N2 * t1 + A1 * A2 * t2 - A1 * N2 - A2**2 * t1,
        A1 * A2 * t1 + N0 * N1 * t2 - A2 * N1 - A1**2 * t2,
    ]) / det
    ss = build_model(p, "paper").ss
    np.testing.assert_allclose(ss.a[3:, :3], a_lower, rtol=1e-7, atol=1e-9 * np.abs(a_lower).max())
    np.testing.assert_allclose(ss.a[:3, 3:], np.eye(3))
    np.testing.assert_allclose(ss.b[3:, 0], b_lower, rtol=1e-7)
    np.testing.assert_allclose(ss.c[0, :3], [1, d1[0], d1[1]])
    np.testing.assert_allclose(ss.c[1, :3], [1, psi[0, -1] / L, psi[1, -1] / L])


@pytest.mark.parametrize("n_modes", [2, 5])
def test_exact_pinned_model_has_the_characteristic_equation_frequencies(n_modes):
    p = BeamParams(length_m=0.8, n_modes=n_modes)
    model = build_model(p)
    expected = mode_set(p, "pinned").frequencies_rad_s / (2 * np.pi)
    np.testing.assert_allclose(model.natural_frequencies_hz, expected, rtol=1e-9)
    assert np.max(np.abs(model.mass_matrix[0, 1:])) < 1e-9 * model.mass_matrix[0, 0]  # pinned modes decouple


def test_clamped_basis_converges_to_the_system_frequencies():
    p = BeamParams(length_m=1.2)
    clamped = build_model(p, basis="clamped", n_modes=16).natural_frequencies_hz[:4]
    exact = mode_set(p, "pinned", 4).frequencies_rad_s / (2 * np.pi)
    np.testing.assert_allclose(clamped, exact, rtol=1e-3)


@pytest.mark.parametrize("fidelity", ["exact", "paper"])
@pytest.mark.parametrize("output", ["hub_angle_rad", "tip_angle_rad"])
def test_positive_torque_gives_positive_rigid_motion(fidelity, output):
    p = BeamParams(length_m=0.8)
    s = 1e-4j
    gain = s**2 * _transfer(build_model(p, fidelity).ss, output, s)
    assert gain.real == pytest.approx(1.0 / p.rigid_inertia_kgm2, rel=1e-5)


@pytest.mark.parametrize("basis", ["pinned", "clamped"])
def test_quasi_static_strain_matches_the_bending_moment_of_uniform_acceleration(basis):
    """Under steady angular acceleration alpha the moment at x is alpha (int_x^L rho A s (s-x) ds + m L (L-x))."""
    p = BeamParams(length_m=0.8)
    model = build_model(p, basis=basis, gauge_xi=(0.0, 0.5), n_modes=16)
    torque = 0.1
    alpha = torque / model.mass_matrix[0, 0]
    flex = np.linalg.solve(model.stiffness_matrix[1:, 1:], model.input_vector[1:] * torque - model.mass_matrix[1:, 0] * alpha)
    strain = model.strain_rows @ np.concatenate(([0.0], flex))
    L, rho_a = p.length_m, p.mass_per_length_kgm
    moment = [alpha * (rho_a * (L**3 / 3 - x * L**2 / 2 + x**3 / 6) + p.tip_mass_kg * L * (L - x)) for x in (0.0, 0.5 * L)]
    # the trailing surface is compressed: strain = (w/2) curvature = -(w/2) M / EI
    np.testing.assert_allclose(strain, -0.5 * p.width_m * np.array(moment) / p.flexural_rigidity_nm2, rtol=1e-4)


def test_modal_damping_sets_the_pole_damping_ratios():
    p = BeamParams(length_m=0.8, n_modes=3, modal_damping=(0.01, 0.02, 0.05))
    poles = np.linalg.eigvals(build_model(p).ss.a)
    flexible = poles[np.abs(poles) > 1.0]
    flexible = flexible[flexible.imag > 0]
    ratios = np.sort(-flexible.real / np.abs(flexible))
    np.testing.assert_allclose(ratios, [0.01, 0.02, 0.05], rtol=1e-9)


def test_hub_friction_gives_the_rigid_decay_pole():
    p = BeamParams(length_m=0.8, hub_friction_nms=1e-4)
    poles = np.linalg.eigvals(build_model(p).ss.a)
    slow = poles[np.argsort(np.abs(poles))][1]
    assert slow.real == pytest.approx(-1e-4 / p.rigid_inertia_kgm2, rel=1e-3)
    assert abs(slow.imag) < 1e-12


def test_layout_and_hub_output_definition():
    p = BeamParams(length_m=0.4, n_modes=3)
    model = build_model(p, gauge_xi=(0.05, 0.3))
    ss = model.ss
    assert ss.state_names == ("theta_rad", "phi_1_m", "phi_2_m", "phi_3_m",
                              "theta_rate_rad_s", "phi_1_rate_m_s", "phi_2_rate_m_s", "phi_3_rate_m_s")
    assert ss.input_names == ("torque_nm",)
    assert ss.output_names == ("hub_angle_rad", "tip_angle_rad", "strain_0", "strain_1")
    slope = model.modes.values(0.0, 1)[:, 0] / p.length_m
    np.testing.assert_allclose(ss.c[0], np.concatenate(([1.0], slope, np.zeros(4))))
    np.testing.assert_allclose(ss.c[3, 1:4], 0.5 * p.width_m * model.modes.values(0.3, 2)[:, 0] / p.length_m**2)
    assert np.all(ss.d == 0.0)


@pytest.mark.parametrize("kwargs, field", [
    ({"fidelity": "rough"}, "fidelity"),
    ({"gauge_xi": (1.2,)}, "gauge_xi"),
    ({"gauge_xi": ()}, "gauge_xi"),
    ({"n_modes": 41}, "n_modes"),
])
def test_bad_arguments(kwargs, field):
    with pytest.raises(ValueError, match=field):
        build_model(BeamParams(), **kwargs)


def test_per_mode_damping_with_other_mode_count_is_refused():
    with pytest.raises(ValueError, match="modal_damping"):
        build_model(BeamParams(n_modes=2, modal_damping=(0.01, 0.02)), n_modes=4)


def test_gear_scales_the_input_and_the_reflected_rotor_is_hub_inertia():
    geared = build_model(BeamParams(gear_ratio=4.0, rotor_inertia_kgm2=1e-4))
    direct = build_model(BeamParams(hub_inertia_kgm2=0.01 + 16 * 1e-4))
    np.testing.assert_allclose(geared.ss.a, direct.ss.a, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(geared.ss.b, 4.0 * direct.ss.b, rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(geared.natural_frequencies_hz, direct.natural_frequencies_hz, rtol=1e-12)
    np.testing.assert_array_equal(geared.input_vector, direct.input_vector)
