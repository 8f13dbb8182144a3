"""No nearest-length fallback: a beam without a shipped entry is tuned on the spot (one line on stderr); a failed
tune exits 1, a length outside the tuner's range 2."""

import pytest

from flexsim.params import BeamParams
from hil.cli import _tuning, build_parser, main
from hil.cli.sim import settings_from
from hil.core.errors import RunFailed
from hil.core.settings_file import ControllerSettings
from hil.core.tuning_table import tuned_entry

TUNED = ControllerSettings(BeamParams(length_m=0.6, n_modes=4, modal_damping=0.005),
                           {"q": 0.2, "s": 0.12, "learning_rate": 0.05, "weight_seed": 0}, gauge_xi=(0.05, 0.55))


class _Result:
    """What ``tune_beam`` returns, as far as ``tuned_on_the_spot`` reads it."""

    def __init__(self, meets_margins: bool = True) -> None:
        self.best = type("Best", (), {"meets_margins": meets_margins})()
        self.succeeded = meets_margins

    def controller_settings(self) -> ControllerSettings:
        return TUNED


@pytest.fixture
def tuner(monkeypatch):
    """The tuner replaced by a stub; ``calls`` lists the beams it was asked for."""
    calls = []

    def tune_beam(beam, gauges=None):
        calls.append(beam)
        return _Result()

    monkeypatch.setattr(_tuning, "tune_beam", tune_beam)
    return calls


def test_shipped_lengths_run_without_tuning(tuner):
    settings = settings_from(build_parser().parse_args(["sim", "--length-m", "0.4"]))
    assert settings.controller_settings == tuned_entry(0.4).controller_settings and tuner == []


def test_another_length_is_tuned_on_the_spot_and_said_so(tuner, capsys):
    settings = settings_from(build_parser().parse_args(["sim", "--length-m", "0.6", "--q", "2"]))
    assert tuner == [BeamParams(length_m=0.6)]
    assert settings.controller_settings == {"q": 2.0, "s": 0.12, "learning_rate": 0.05, "weight_seed": 0}
    assert settings.plant.gauge_xi == (0.05, 0.55) and settings.plant.beam == BeamParams(length_m=0.6)
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    for words in ("no shipped settings for --length-m 0.6: tuned on the spot in", "flexlink tune --length-m 0.6 --out DIR",
                  "--settings DIR/settings.toml"):
        assert words in err


def test_every_verb_tunes_a_beam_file_that_is_not_the_built_in_one(tuner, tmp_path):
    from flexsim.beam_file import dump_beam
    from hil.cli.export_c import configuration

    path = dump_beam(BeamParams(length_m=0.4, gear_ratio=5.0), tmp_path / "arm.toml")
    config, _ = configuration(build_parser().parse_args(["export-c", "--beam", str(path), "--out", "x"]))
    assert config.q == 0.2 and config.gauge_count == 2
    scenario = _tuning.scenario_from_cli(build_parser().parse_args(["hil", "run", "--beam", str(path)]))
    assert scenario.settings.controller_settings["q"] == 0.2 and scenario.data["tuned"] is False
    assert scenario.settings.plant.beam.gear_ratio == 5.0 and len(tuner) == 2


def test_a_failed_tune_on_the_spot_exits_1(monkeypatch, capsys):
    monkeypatch.setattr(_tuning, "tune_beam", lambda beam, gauges=None: _Result(meets_margins=False))
    with pytest.raises(RunFailed, match="margins are not met"):
        _tuning.tuned_on_the_spot(BeamParams(length_m=0.6), "--length-m 0.6")
    assert main(["sim", "--length-m", "0.6"]) == 1
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize("argv", [["sim", "--length-m", "3.0"], ["export-c", "--length-m", "3.0", "--out", "x"],
                                  ["tune", "--length-m", "5"]], ids=lambda a: a[0])
def test_a_length_outside_the_tuners_range_exits_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "outside the tuner's range; allowed 0.2 <= length_m <= 2 m" in err


@pytest.mark.slow
def test_sim_tunes_an_unshipped_length_end_to_end(capsys):
    assert main(["sim", "--length-m", "0.6", "--duration-s", "2", "--reference", "square:0.5:2"]) == 0
    assert "tuned on the spot in" in capsys.readouterr().err
