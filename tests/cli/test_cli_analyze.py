"""``flexlink analyze``: JSON content against the library, critical length, figures, errors."""

import json

import numpy as np

from flexsim.analysis import critical_length_m, system_frequencies_hz, tip_zeros
from flexsim.model import build_model
from flexsim.params import BeamParams
from hil.cli import main


def _run(capsys, *argv):
    code = main(["analyze", *argv])
    return code, capsys.readouterr()


def test_json_summary(capsys):
    code, out = _run(capsys, "--length-m", "0.8", "--json")
    assert code == 0
    data = json.loads(out.out)
    assert set(data) == {"length_m", "fidelity", "modes", "natural_frequencies_hz", "poles", "tip_zeros", "hub_zeros", "rhp_tip_zeros"}
    assert data["length_m"] == 0.8 and data["fidelity"] == "exact" and data["modes"] == 2
    np.testing.assert_allclose(data["natural_frequencies_hz"], system_frequencies_hz(BeamParams(length_m=0.8), 2), rtol=1e-9)
    zeros = np.array([complex(re, im) for re, im in data["tip_zeros"]])
    expected = tip_zeros(build_model(BeamParams(length_m=0.8)))
    np.testing.assert_allclose(np.sort_complex(zeros), np.sort_complex(expected), rtol=1e-9)
    assert all(re > 0 for re, _ in data["rhp_tip_zeros"]) and len(data["rhp_tip_zeros"]) == 2
    assert len(data["poles"]) == 6 and len(data["hub_zeros"]) == 4


def test_readable_summary_mentions_frequencies(capsys):
    code, out = _run(capsys, "--length-m", "1.4", "--fidelity", "paper", "--modes", "3")
    assert code == 0
    assert "L = 1.4 m, paper model, 3 modes" in out.out and "natural frequencies [Hz]" in out.out


def test_critical_length_json(capsys):
    code, out = _run(capsys, "critical-length", "--fidelity", "paper", "--json")
    assert code == 0
    assert json.loads(out.out) == {"critical_length_m": critical_length_m("paper", 2)}
    code, out = _run(capsys, "critical-length", "--json")
    assert json.loads(out.out) == {"critical_length_m": None}


def test_plots_are_written(capsys, tmp_path):
    code, _ = _run(capsys, "--length-m", "0.4", "--plot", str(tmp_path))
    assert code == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["fig1_frequencies.png", "fig9_gauge_prediction.png", "pole_zero_0.4m.png", "pole_zero_0.8m.png", "pole_zero_1.4m.png"]
    for path in tmp_path.iterdir():
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_length_is_a_configuration_error(capsys):
    code, out = _run(capsys, "--length-m", "-1")
    assert code == 2 and "length_m" in out.err
    code, out = _run(capsys, "--modes", "9")
    assert code == 2 and "n_modes" in out.err


def test_the_gauge_figure_is_of_the_requested_length(capsys, tmp_path, monkeypatch):
    from flexsim.gauge import gauge_prediction
    from hil.studies import analysis_plots

    drawn = {}

    def spy(params, **kwargs):
        prediction = gauge_prediction(params, **kwargs)
        drawn[params.length_m] = prediction.tip_true_rad
        return prediction

    monkeypatch.setattr(analysis_plots, "gauge_prediction", spy)
    for length in ("0.6", "1.0"):
        code, _ = _run(capsys, "--length-m", length, "--plot", str(tmp_path / length))
        assert code == 0
    assert sorted(drawn) == [0.6, 1.0]
    assert not np.array_equal(drawn[0.6][:len(drawn[1.0])], drawn[1.0][:len(drawn[0.6])])
    figures = [(tmp_path / length / "fig9_gauge_prediction.png").read_bytes() for length in ("0.6", "1.0")]
    assert figures[0] != figures[1]
