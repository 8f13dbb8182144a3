"""The reproduction table: both sensings' columns, from the runs they name."""

import re

from hil.studies.paper import PaperReport, run_case
from hil.studies.paper_cases import case_by_name
from hil.studies.paper_report import results_table


def test_the_table_has_the_paper_and_the_realistic_sensing_columns():
    case = case_by_name("fig5")
    realistic = run_case(case, duration_s=20.0)
    ideal = run_case(case, duration_s=20.0, sensing="paper")
    report = PaperReport("exact", "float", [realistic], [realistic], [realistic], {}, realistic, [], None, [ideal])
    head, _, row = results_table(report).splitlines()
    columns = [c.strip() for c in re.split(r"(?<!\\)\|", head)[1:-1]]  # "max\|z\|" is one column
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert len(cells) == len(columns)
    by_column = dict(zip(columns, cells))
    p_last, r_last = ideal.sim.metrics.steps[-1], realistic.sim.metrics.steps[-1]
    assert by_column["paper sensing: dwell p-p [mrad]"] == f"{1e3 * p_last.dwell_peak_to_peak_rad:.1f}"
    assert by_column["paper sensing: dwell HF torque RMS [N·m]"] == f"{p_last.dwell_torque_hf_rms_nm:.3f}"
    assert by_column["dwell HF torque RMS [N·m]"] == f"{r_last.dwell_torque_hf_rms_nm:.3f}"
    assert by_column["paper sensing: lr"] == f"{case.learning_rate_for('paper'):g}"
    assert by_column["paper sensing: converged"] == "**too short**" == by_column[
        "realistic sensing: converged (exact, float, 100 s)"]
