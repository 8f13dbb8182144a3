"""A suite's HTML report (``flexlink hil suite --html FILE``): one self-contained file.

- a header: counts by status, wall time [s], timing, parallelism, start (UTC);
- a summary table: one row per case (status, name, scenario file, wall time, transport, failures),
  each name a link to the case's section;
- per case: its criteria (pass/FAIL, name, measured, limit), the failure or error text, the loop
  plot (tip, hub, torque: ``hil.core.plots`` via ``hil.logs.report.write_report``) and the timing
  histograms inline as base64 PNG, and links, relative to the HTML file, to the case's MCAP and
  Markdown report.

Inline CSS, no script, no external resource: the file opens anywhere, and the MCAP links work as
long as the file stays where it was written relative to the suite's run directories.
"""

from __future__ import annotations

import base64
import html
import os
from pathlib import Path
from urllib.parse import quote

from hil.rig.suite import STATUSES, CaseResult, SuiteResult

STYLE = """
body { font-family: sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #eee; }
.passed { background: #d8f5d8; } .failed, .error { background: #f8d0d0; } .invalid { background: #fbe8b8; }
img { max-width: 100%; border: 1px solid #ccc; margin: 0.3em 0; }
pre { background: #f4f4f4; padding: 0.5em; white-space: pre-wrap; }
"""
PLOTS = (("loop", "tip, hub and torque"), ("timing", "timing histograms"))


def html_report(result: SuiteResult, html_dir: Path) -> str:
    """The HTML text of ``result``; links are relative to ``html_dir``, where the file will be."""
    title = "flexlink hil suite"
    parts = [f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>"
             f"<style>{STYLE}</style></head><body>", f"<h1>{title}</h1>", _header(result),
             _summary_table(result, html_dir)]
    parts += [_case_section(index, case, html_dir) for index, case in enumerate(result.cases)]
    return "\n".join(parts) + "\n</body></html>\n"


def write_html(result: SuiteResult, path: Path) -> Path:
    """Write the report of ``result`` to ``path`` (UTF-8)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(html_report(result, path.parent.absolute()), encoding="utf-8")
    return path


def relative(path: Path, start: Path) -> str:
    """``path`` relative to the directory ``start`` (``..`` where needed), ``/``-separated and URL-safe."""
    return "/".join(quote(part) for part in Path(os.path.relpath(path.absolute(), start)).parts)


def _header(result: SuiteResult) -> str:
    counts = ", ".join(f"{result.count(status)} {status}" for status in STATUSES)
    return (f"<p id=\"totals\">{len(result.cases)} cases: {counts}; {result.time_s:.1f} s wall time, "
            f"{html.escape(result.timing)}, parallel {result.parallel}, started "
            f"{result.started:%Y-%m-%d %H:%M:%S} UTC</p>")


def _summary_table(result: SuiteResult, html_dir: Path) -> str:
    rows = ["<table id=\"summary\"><tr><th>status</th><th>case</th><th>scenario</th><th>time [s]</th>"
            "<th>transport</th><th>log</th><th>failures</th></tr>"]
    for index, case in enumerate(result.cases):
        transport = (case.summary or {}).get("transport", "n/a")
        rows.append(f"<tr class=\"{case.status}\"><td>{case.status}</td>"
                    f"<td><a href=\"#case{index}\">{html.escape(case.case.name)}</a></td>"
                    f"<td>{html.escape(str(case.case.source))}</td><td>{case.time_s:.1f}</td>"
                    f"<td>{html.escape(str(transport))}</td><td>{_mcap_link(case, html_dir)}</td>"
                    f"<td>{html.escape('; '.join(_problems(case)))}</td></tr>")
    return "\n".join(rows + ["</table>"])


def _problems(case: CaseResult) -> list[str]:
    if case.error is not None:
        return [f"{case.error[0]}: {case.error[1]}"]
    return list(case.failures)


def _mcap_link(case: CaseResult, html_dir: Path) -> str:
    if not case.mcap.is_file():
        return "none"
    return f"<a href=\"{relative(case.mcap, html_dir)}\">{html.escape(case.mcap.name)}</a>"


def _case_section(index: int, case: CaseResult, html_dir: Path) -> str:
    parts = [f"<section id=\"case{index}\" class=\"case\"><h2 class=\"{case.status}\">{case.status}: "
             f"{html.escape(case.case.name)}</h2>",
             f"<p>scenario {html.escape(str(case.case.source))}, channel {html.escape(case.channel)}, "
             f"{case.time_s:.1f} s; log {_mcap_link(case, html_dir)}{_report_link(case, html_dir)}</p>"]
    if case.criteria:
        parts.append("<table class=\"criteria\"><tr><th></th><th>criterion</th><th>measured</th><th>limit</th></tr>")
        parts += [f"<tr class=\"{'passed' if c['passed'] else 'failed'}\"><td>{'pass' if c['passed'] else 'FAIL'}</td>"
                  f"<td>{html.escape(c['name'])}</td><td>{html.escape(str(c['measured']))}</td>"
                  f"<td>{html.escape(str(c['limit']))}</td></tr>" for c in case.criteria]
        parts.append("</table>")
    if case.error is not None:
        parts.append(f"<pre>{html.escape(case.error[2])}</pre>")
    parts += [_image(case.files[role], alt) for role, alt in PLOTS if role in case.files]
    return "\n".join(parts + ["</section>"])


def _report_link(case: CaseResult, html_dir: Path) -> str:
    report = case.files.get("report")
    return "" if report is None else f", report <a href=\"{relative(report, html_dir)}\">{html.escape(report.name)}</a>"


def _image(path: Path, alt: str) -> str:
    """``path`` (a PNG) inline as a base64 data URI."""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f"<figure><img alt=\"{html.escape(alt)}\" src=\"data:image/png;base64,{data}\"><figcaption>" \
           f"{html.escape(alt)}</figcaption></figure>"
