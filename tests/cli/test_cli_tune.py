"""``flexlink tune --cost full-state``: the full-state cost placed like the extended one; refusals exit 2."""

import json

from hil.cli import main


def test_full_state_ship_is_refused(capsys):
    assert main(["tune", "--length-m", "0.4", "--cost", "full-state", "--ship"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--ship" in err and "full-state" in err


def test_full_state_tune_prints_its_design_and_margins(capsys):
    code = main(["tune", "--length-m", "0.2", "--gauges", "1", "--cost", "full-state", "--no-verify", "--json"])
    entry = json.loads(capsys.readouterr().out)
    settings = entry["controller_settings"]
    assert settings["cost"] == "full-state" and len(settings["state_weights"]) == 4  # 0.2 m: one mode below Nyquist
    assert entry["analysis"]["full_state_design"]["full_state_modes"] == 1
    assert code == (0 if entry["analysis"]["meets_margins"] else 1)  # exit 1 when the margins are not met
