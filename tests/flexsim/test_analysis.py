"""Analysis: poles and zeros against independent polynomial computations; the critical length."""

import numpy as np
import pytest
from scipy.signal import ss2tf

from flexsim.analysis import (
    analyze, critical_length_m, frequencies_vs_length, hub_zeros, poles, real_axis_pairs, rhp, tip_zeros,
)
from flexsim.model import build_model
from flexsim.modes import mode_set
from flexsim.params import BeamParams


def _polynomial_zeros(ss, output):
    num, _ = ss2tf(ss.a, ss.b, ss.c[[ss.output_index(output)]], ss.d[[ss.output_index(output)]])
    coefficients = np.where(np.abs(num[0]) > 1e-9 * np.abs(num[0]).max(), num[0], 0.0)  # round-off odd terms
    return np.roots(np.trim_zeros(coefficients, "f"))


@pytest.mark.parametrize("fidelity", ["exact", "paper"])
@pytest.mark.parametrize("length_m", [0.4, 1.4])
def test_zeros_match_the_transfer_function_numerator(fidelity, length_m):
    model = build_model(BeamParams(length_m=length_m), fidelity)
    for output, zeros in (("tip_angle_rad", tip_zeros(model)), ("hub_angle_rad", hub_zeros(model))):
        expected = _polynomial_zeros(model.ss, output)
        assert len(zeros) == len(expected) == 4
        for z in expected:
            assert np.min(np.abs(zeros - z)) < 1e-5 * abs(z)


def test_poles_are_the_rigid_pair_and_the_system_frequencies():
    p = BeamParams(length_m=0.8, n_modes=3)
    found = poles(build_model(p).ss)
    omega = mode_set(p, "pinned").frequencies_rad_s
    assert np.all(np.abs(found[:2]) < 1e-6)
    np.testing.assert_allclose(np.sort(found[found.imag > 1e-6].imag), omega, rtol=1e-9)


def test_hub_zeros_are_imaginary_and_interlace_the_poles():
    model = build_model(BeamParams(length_m=1.2, n_modes=4))
    zeros = hub_zeros(model)
    assert np.all(np.abs(zeros.real) < 1e-6 * np.abs(zeros))
    zero_w = np.sort(zeros.imag[zeros.imag > 0])
    pole_w = np.sort(poles(model.ss).imag)
    pole_w = pole_w[pole_w > 1e-6]
    assert np.all(zero_w[0] < pole_w[0]) and np.all(pole_w[:-1] < zero_w[1:]) and np.all(zero_w[1:] < pole_w[1:])


def test_rhp_and_real_axis_pair_counting():
    values = np.array([2.0 + 0j, -2.0, 3 + 4j, 1e-12 + 5j, -1 - 1j])
    np.testing.assert_allclose(rhp(values), [2.0, 3 + 4j])
    assert real_axis_pairs(values) == 1


def test_paper_critical_length_near_the_papers_1_2_m_and_a_real_transition():
    length = critical_length_m("paper", 2)
    assert 1.15 < length < 1.3  # the paper: "approximately 1.2 m"
    below = tip_zeros(build_model(BeamParams(length_m=length - 0.01), "paper"))
    above = tip_zeros(build_model(BeamParams(length_m=length + 0.01), "paper"))
    assert real_axis_pairs(below) == 1 and real_axis_pairs(above) == 2
    imaginary = below[np.abs(below.real) < 1e-6 * np.abs(below)]
    assert len(imaginary) == 2  # the second pair is still on the j-omega axis just below


def test_exact_model_has_no_critical_length_because_its_tip_zeros_are_real():
    assert critical_length_m("exact", 2) is None
    for length_m in (0.1, 0.8, 3.0):
        zeros = tip_zeros(build_model(BeamParams(length_m=length_m, n_modes=4)))
        assert np.all(np.abs(zeros[:4].imag) < 1e-6 * np.abs(zeros[:4]))


def test_frequencies_vs_length_decrease():
    freqs = frequencies_vs_length(np.array([0.2, 0.4, 0.8, 1.6]))
    assert freqs.shape == (4, 4)
    assert np.all(np.diff(freqs, axis=0) < 0) and np.all(np.diff(freqs, axis=1) > 0)


def test_analyze_collects_consistent_fields():
    result = analyze(BeamParams(length_m=1.4, n_modes=2), "paper")
    assert result.length_m == 1.4 and result.fidelity == "paper" and result.modes == 2
    assert len(result.natural_frequencies_hz) == 2 and len(result.poles) == 6
    np.testing.assert_allclose(result.rhp_tip_zeros, rhp(result.tip_zeros))
    assert len(result.rhp_tip_zeros) == 2
