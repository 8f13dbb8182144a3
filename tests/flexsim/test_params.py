"""BeamParams: defaults from the paper, derived quantities by hand, validation."""

import math

import pytest

from flexsim.params import BeamParams


def test_defaults_are_the_papers_generic_manipulator():
    p = BeamParams()
    assert (p.hub_inertia_kgm2, p.density_kgm3, p.width_m, p.height_m, p.tip_mass_kg, p.youngs_modulus_pa) == (
        0.01, 2700.0, 0.001, 0.02, 0.05, 71.0e9)
    assert p.length_m == 0.4 and p.n_modes == 2


def test_derived_quantities_by_hand():
    p = BeamParams(length_m=0.8)
    second_moment = 0.02 * 0.001**3 / 12.0  # bending about the thin side
    assert p.second_moment_m4 == pytest.approx(second_moment, rel=1e-14)
    assert p.flexural_rigidity_nm2 == pytest.approx(71e9 * second_moment, rel=1e-14)
    assert p.area_m2 == pytest.approx(2e-5, rel=1e-14)
    assert p.mass_per_length_kgm == pytest.approx(0.054, rel=1e-14)
    assert p.beam_mass_kg == pytest.approx(0.054 * 0.8, rel=1e-14)
    assert p.rigid_inertia_kgm2 == pytest.approx(0.01 + 0.054 * 0.8**3 / 3 + 0.05 * 0.64, rel=1e-14)
    assert p.frequency_scale_rad_s == pytest.approx(math.sqrt(71e9 * second_moment / (0.054 * 0.8**4)), rel=1e-14)


def test_damping_ratios_scalar_and_per_mode():
    assert BeamParams(n_modes=3, modal_damping=0.02).damping_ratios == (0.02, 0.02, 0.02)
    assert BeamParams(n_modes=2, modal_damping=(0.01, 0.03)).damping_ratios == (0.01, 0.03)


def test_helpers_copy():
    p = BeamParams(modal_damping=0.05, hub_friction_nms=0.1)
    assert p.with_length(1.2).length_m == 1.2 and p.with_length(1.2).tip_mass_kg == p.tip_mass_kg
    assert p.with_modes(5).n_modes == 5
    assert p.undamped().damping_ratios == (0.0, 0.0) and p.undamped().hub_friction_nms == 0.0


@pytest.mark.parametrize(
    "field, value",
    [("hub_inertia_kgm2", 0.0), ("density_kgm3", -1.0), ("width_m", float("nan")), ("height_m", 2.0),
     ("tip_mass_kg", -0.1), ("youngs_modulus_pa", 1.0), ("length_m", 0.01), ("length_m", 11.0),
     ("n_modes", 0), ("n_modes", 9), ("n_modes", 2.0), ("modal_damping", -0.1), ("modal_damping", 1.5),
     ("hub_friction_nms", -1.0), ("coulomb_friction_nm", -0.01), ("coulomb_friction_nm", float("inf")),
     ("stribeck_velocity_rad_s", 0.0), ("gear_ratio", 0.5), ("gear_ratio", 2000.0), ("rotor_inertia_kgm2", -1e-6)],
)
def test_bad_field_raises_naming_it(field, value):
    with pytest.raises(ValueError, match=field):
        BeamParams(**{field: value})


def test_per_mode_damping_length_must_match():
    with pytest.raises(ValueError, match="modal_damping"):
        BeamParams(n_modes=3, modal_damping=(0.01, 0.02))


def test_static_friction_below_coulomb_is_rejected_naming_the_range():
    with pytest.raises(ValueError, match=r"static_friction_nm = 0.05 is out of range; allowed 0.06 <= static_friction_nm"):
        BeamParams(coulomb_friction_nm=0.06, static_friction_nm=0.05)


def test_drive_defaults_are_off_and_the_rotor_reaches_the_hub_through_the_gear_squared():
    p = BeamParams()
    assert (p.coulomb_friction_nm, p.static_friction_nm, p.gear_ratio, p.rotor_inertia_kgm2) == (0.0, 0.0, 1.0, 0.0)
    assert not p.has_dry_friction and p.total_hub_inertia_kgm2 == p.hub_inertia_kgm2
    geared = BeamParams(gear_ratio=5.0, rotor_inertia_kgm2=2e-5)
    assert geared.total_hub_inertia_kgm2 == pytest.approx(0.01 + 25 * 2e-5, rel=1e-14)
    assert geared.rigid_inertia_kgm2 == pytest.approx(p.rigid_inertia_kgm2 + 25 * 2e-5, rel=1e-14)
    assert BeamParams(static_friction_nm=0.01).has_dry_friction
    assert not BeamParams(coulomb_friction_nm=0.05, static_friction_nm=0.06).undamped().has_dry_friction
