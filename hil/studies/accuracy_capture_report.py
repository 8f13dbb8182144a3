"""The fixed-vs-float comparison on a capture as JSON, Markdown and a PNG (``flexlink accuracy --capture``).

``capture_json(comparison, about)`` is the machine-readable summary (keys ``capture_torque_max_error_lsb``,
``..._rms_error_lsb``, ``..._max_error_nm``, ``..._rms_error_nm``, ``capture_weight_max_diff``,
``capture_steps``, ``capture_state_differences``, as the accuracy report's open-loop keys) with ``about``
(the source, its kind, the recorded controller and whether its replay matched); ``write_capture_report``
writes ``accuracy_capture.json``, ``accuracy_capture.md`` and ``figures/accuracy_capture.png``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from hil.studies.accuracy_capture import CaptureComparison  # noqa: E402
from hil.studies.accuracy_compare import OPEN_LOOP_TOLERANCE_LSB  # noqa: E402
from hil.studies.accuracy_report import figure_path, number  # noqa: E402


def capture_json(comparison: CaptureComparison, about: Mapping[str, Any]) -> dict[str, Any]:
    """The comparison's figures and ``about`` as one JSON object (NaN as null)."""
    return dict(about) | {
        "capture_steps": comparison.steps, "capture_learning": comparison.learning,
        "capture_torque_max_error_lsb": number(comparison.torque_lsb.max),
        "capture_torque_rms_error_lsb": number(comparison.torque_lsb.rms),
        "capture_torque_max_error_nm": number(comparison.torque_nm.max),
        "capture_torque_rms_error_nm": number(comparison.torque_nm.rms),
        "capture_weight_max_diff": comparison.weight_diff_max,
        "capture_state_differences": comparison.state_differences,
        "open_loop_tolerance_lsb": OPEN_LOOP_TOLERANCE_LSB,
    }


def capture_summary(data: Mapping[str, Any]) -> str:
    """One readable line of the headline numbers of ``capture_json``."""
    return (f"capture {data['source']} ({data['kind']}, {data['capture_steps']} steps, learning "
            f"{'on' if data['capture_learning'] else 'frozen'}; replay of the recorded {data['controller']} controller: "
            f"{'MATCH' if data['replay_matched'] else 'MISMATCH'}): torque fixed - float max "
            f"{data['capture_torque_max_error_lsb']:g} LSB (RMS {data['capture_torque_rms_error_lsb']:.3f}), max "
            f"{data['capture_torque_max_error_nm']:.3g} N*m (RMS {data['capture_torque_rms_error_nm']:.3g}); "
            f"state differences {data['capture_state_differences']}; max weight difference at the end "
            f"{data['capture_weight_max_diff']:.3g}")


def _figure(comparison: CaptureComparison, path: Path) -> Path:
    diff = comparison.torque_diff_lsb
    fig, (series, histogram) = plt.subplots(1, 2, figsize=(9, 3.5), width_ratios=(2, 1))
    series.plot(np.arange(len(diff)), diff, lw=0.6)
    series.set_xlabel("step")
    series.set_ylabel("torque fixed − float [LSB Q15]")
    series.set_title("recorded sensor stream, per step")
    histogram.hist(diff, bins=np.arange(diff.min() - 0.5, diff.max() + 1.5), rwidth=0.8)
    histogram.set_yscale("log")
    histogram.set_xlabel("torque fixed − float [LSB Q15]")
    histogram.set_ylabel("steps")
    for axes in (series, histogram):
        axes.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def capture_markdown(data: Mapping[str, Any], command: str) -> str:
    """The Markdown page of ``capture_json``'s ``data``."""
    return "\n".join([
        "# Fixed point vs float on a capture", "", f"`{command}`", "",
        f"Source: `{data['source']}` ({data['kind']} run), recorded controller {data['controller']}; its replay on "
        f"the recorded frames: **{'MATCH' if data['replay_matched'] else 'MISMATCH'}** "
        f"({data['replay_compared']} torque commands compared), so the stream below is "
        f"{'exactly' if data['replay_matched'] else 'NOT exactly'} what it saw.", "",
        "Both controllers (fixed point and its float64 twin) from the same initial weights, given every call the "
        "run's controller node made (each sample's measurement, enable/disable, learning, resets), learning as "
        "the run learned. Torque difference fixed − float of the Q15 command (1 LSB = torque limit / 32768).", "",
        "| learning | steps | max [LSB] | RMS [LSB] | max [N·m] | RMS [N·m] | state differences | max weight diff at end |",
        "|---|---|---|---|---|---|---|---|",
        f"| {'on' if data['capture_learning'] else 'frozen'} | {data['capture_steps']} "
        f"| {data['capture_torque_max_error_lsb']:.0f} | {data['capture_torque_rms_error_lsb']:.3f} "
        f"| {data['capture_torque_max_error_nm']:.3g} | {data['capture_torque_rms_error_nm']:.3g} "
        f"| {data['capture_state_differences']} | {data['capture_weight_max_diff']:.3g} |", "",
        f"Open-loop tolerance of the accuracy report (learning on): {data['open_loop_tolerance_lsb']} LSB.", "",
        "![torque difference on the capture](figures/accuracy_capture.png)", "",
    ])


def write_capture_report(comparison: CaptureComparison, about: Mapping[str, Any], out: Path, command: str) -> list[Path]:
    """``accuracy_capture.json``, ``accuracy_capture.md`` and ``figures/accuracy_capture.png`` into ``out``."""
    (out / "figures").mkdir(parents=True, exist_ok=True)
    data = capture_json(comparison, about)
    json_path, md_path = out / "accuracy_capture.json", out / "accuracy_capture.md"
    json_path.write_text(json.dumps(data, indent=2) + "\n")
    md_path.write_text(capture_markdown(data, command))
    return [json_path, md_path, _figure(comparison, figure_path(out, "capture"))]
