"""Reference profile parsing and evaluation."""

import pytest

from hil.core.reference import parse_reference


def test_square_wave_alternates_between_amplitude_and_zero():
    ref = parse_reference("square:0.5:10")
    assert [ref.angle_rad(t) for t in (0.0, 4.99, 5.0, 9.99, 10.0, 15.1)] == [0.5, 0.5, 0.0, 0.0, 0.5, 0.0]
    assert ref.step_amplitude_rad == 0.5


def test_step_and_file(tmp_path):
    assert parse_reference("step:0.3").angle_rad(2.0) == 0.3
    path = tmp_path / "ref.csv"
    path.write_text("time_s,angle_rad\n0,0\n1,0\n1,0.4\n3,0.2\n")
    ref = parse_reference(f"file:{path}")
    assert ref.angle_rad(0.5) == 0.0
    assert ref.angle_rad(2.0) == pytest.approx(0.3)
    assert ref.angle_rad(10.0) == pytest.approx(0.2)
    assert ref.step_amplitude_rad == pytest.approx(0.4)


@pytest.mark.parametrize(
    "spec, message",
    [
        ("sine:1:2", "unknown kind"),
        ("square:0.5", "square needs"),
        ("square:0.5:0", "period_s = 0.0 is out of range"),
        ("step:abc", "not a number"),
        ("file:/nonexistent.csv", "does not exist"),
    ],
)
def test_bad_specs_name_the_problem(spec, message):
    with pytest.raises(ValueError, match=message):
        parse_reference(spec)


@pytest.mark.parametrize("length_m, spec, step_s", [(0.2, "square:0.5:20", 10.0), (1.4, "square:0.5:20", 10.0),
                                                    (1.41, "square:0.5:40", 20.0), (2.0, "square:0.5:40", 20.0)])
def test_default_reference_has_steps_long_enough_to_settle(length_m, spec, step_s):
    from flexsim.params import BeamParams
    from hil.core.plant import PlantConfig
    from hil.core.reference import default_reference
    from hil.core.settings import SimSettings

    assert default_reference(length_m) == spec
    ref = parse_reference(spec)
    assert ref.angle_rad(step_s - 1e-6) == 0.5 and ref.angle_rad(step_s) == 0.0  # each step lasts step_s
    settings = SimSettings(plant=PlantConfig(beam=BeamParams(length_m=length_m)))
    assert settings.reference == spec
    assert SimSettings(plant=settings.plant, reference="step:0.1").reference == "step:0.1"
