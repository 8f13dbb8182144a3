"""The bundle generator and ``flexlink export-c``: generated constants equal the Python ones."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from firmware_model.c_bundle import can_sources, crc32_slicing_tables, tables_source
from firmware_model.c_golden import read_golden
from firmware_model.c_params import config_from_dict, config_to_dict, master_weights_qm, params_fields, params_header
from firmware_model.config import ControllerConfig, FixedFormats
from firmware_model.fixed_controller import FixedController, FixedParams
from firmware_model.tables import Crc32, TanhTable, TrigTable
from firmware_model.weights import Weights, initial_weights
from flexsim.params import BeamParams
from hil.cli import main
from hil.can.protocol import DBC_PATH
from hil.core.settings_file import ControllerSettings, dump_settings, load_settings

CONFIG = ControllerConfig(
    tip_gain_rad_per_count=(-2e-5, 3e-6), strain_offset_counts=(7, -9), hidden_units=6,
    formats=FixedFormats(weight_frac_bits=22, master_frac_bits=44),
)


def _array(source: str, name: str) -> list[int]:
    body = re.search(rf"{name}(?:\[[^\]]*\])+ = \{{(.*?)\}};", source, re.S).group(1)
    return [int(v.rstrip("u"), 0) for v in re.findall(r"-?0x[0-9A-F]+u?|-?\d+", body)]


def test_tables_source_is_the_python_tables() -> None:
    src = tables_source()
    assert _array(src, "flexctl_tanh_values_q30") == TanhTable(12).values_q30
    assert _array(src, "flexctl_sine_values_q30") == TrigTable(1000).values_q30
    crc = _array(src, "flexctl_crc32_table")
    assert crc[:256] == Crc32().table and crc == [v for t in crc32_slicing_tables() for v in t]


def test_slicing_tables_advance_through_zero_bytes() -> None:
    """flexctl_crc32_table[k][n] is byte n followed by k zero bytes through the byte-wise CRC step."""
    t = Crc32().table
    for k, table in enumerate(crc32_slicing_tables()):
        for n in (0, 1, 0x80, 0xA5, 0xFF):
            c = n
            for _ in range(k + 1):
                c = t[c & 0xFF] ^ (c >> 8)
            assert table[n] == c


def test_params_header_holds_fixed_params_and_weights() -> None:
    p = FixedParams.from_config(CONFIG)
    text = params_header(CONFIG)
    fields = dict((f, v) for f, v, _ in params_fields(CONFIG))
    assert fields["preact_shift"] == str(p.preact_shift)
    assert fields["learning_rate"] == f"{{{p.learning_rate.mant}, {p.learning_rate.shift}}}"
    assert fields["tip_gain"].startswith(f"{{{{{p.tip_gain[0].mant}, {p.tip_gain[0].shift}}}, ")
    for name in (f.name for f in FixedParams.__dataclass_fields__.values()):
        if name not in ("master_limit_qm", "update_limit_qm", "velocity_counts_limit_qv", "counts_per_rev"):
            assert f".{name} " in text or name == "tip_gain", name
    hidden, output = master_weights_qm(CONFIG, None)
    numbers = [int(v) for v in re.findall(r"INT64_C\((-?\d+)\)", text.split("FLEXCTL_WEIGHTS_INIT")[-1])]
    assert numbers == hidden + output
    assert f"0x{FixedController(CONFIG).weight_crc32:08X}u" in text


def test_trained_weights_reach_the_header() -> None:
    w = initial_weights(CONFIG)
    trained = Weights(w.hidden + 0.25, w.output - 0.5)
    assert params_header(CONFIG, trained) != params_header(CONFIG)
    hidden, _ = master_weights_qm(CONFIG, trained)
    assert f"INT64_C({hidden[0]})" in params_header(CONFIG, trained)


def test_can_code_is_integer_only() -> None:
    header, source = can_sources(DBC_PATH)
    assert "flexlink_can_torque_command_pack" in header and "flexlink_can_sensor_frame_unpack" in source
    assert not re.search(r"\b(float|double)\b", header + source)


def test_config_json_round_trip() -> None:
    assert config_from_dict(config_to_dict(CONFIG)) == CONFIG
    with pytest.raises(ValueError, match="unknown ControllerConfig field"):
        config_from_dict({"hiden_units": 3})


def _settings_file(path: Path, config: ControllerConfig) -> Path:
    """A settings file whose configuration is ``config`` (every field in ``[controller]``)."""
    fields = {k: v for k, v in config_to_dict(config).items() if k != "torque_limit_nm"}
    settings = ControllerSettings(BeamParams(), fields, gauge_xi=(0.05, 0.55)[:config.gauge_count],
                                  torque_limit_nm=config.torque_limit_nm)
    dump_settings(settings, path)
    assert load_settings(path).controller_config() == config
    return path


def test_cli_export_c_bundle_builds_and_checks(tmp_path: Path) -> None:
    config_path = _settings_file(tmp_path / "settings.toml", CONFIG)
    weights_path = tmp_path / "w.npz"
    w = initial_weights(CONFIG)
    Weights(w.hidden * 3.0, w.output * 2.0).save(weights_path)
    out = tmp_path / "bundle"
    assert main(["export-c", "--settings", str(config_path), "--weights", str(weights_path), "--out", str(out), "--golden-steps", "600"]) == 0
    for name in ("flexctl.h", "flexctl.c", "fixed.h", "fixed.c", "flexctl_params.h", "flexctl_tables.c",
                 "flexlink_can.h", "flexlink_can.c", "Makefile", "README.md", "hal.h", "flexlink_app.c", "board/startup_m4.c",
                 "board/flexlink-m4.ld", "golden.bin"):
        assert (out / name).is_file(), name
    header, items = read_golden((out / "golden.bin").read_bytes())
    assert header[2] == 600 and header[6] == FixedController(CONFIG, Weights.load(weights_path)).weight_crc32
    result = subprocess.run(["make", "-C", str(out), "-s", "check"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "600 steps, 0 mismatches" in result.stdout


def test_cli_export_c_errors(tmp_path: Path, capsys) -> None:
    assert main(["export-c", "--settings", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "b")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nhidden_units = 99\n")
    assert main(["export-c", "--settings", str(bad), "--out", str(tmp_path / "b")]) == 2
    assert "hidden_units" in capsys.readouterr().err
    np.savez(tmp_path / "w.npz", hidden=np.zeros((3, 10)), output=np.zeros(4))
    assert main(["export-c", "--weights", str(tmp_path / "w.npz"), "--out", str(tmp_path / "b")]) == 2


def test_two_exports_of_the_same_config_are_byte_identical(tmp_path: Path) -> None:
    from firmware_model.c_bundle import export_bundle

    bundles = []
    for name in ("a", "b"):
        out = tmp_path / name
        export_bundle(out, CONFIG, None, DBC_PATH, golden_steps=50)
        bundles.append({str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()})
    assert bundles[0] == bundles[1]
    for name in ("flexlink_can.h", "flexlink_can.c"):
        text = bundles[0][name]
        assert b"generated by cantools version" in text
        assert not re.search(rb"\d\d:\d\d:\d\d", text), name  # no generation time left in
