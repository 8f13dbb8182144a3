"""``hil.rig.html_report``: one self-contained HTML file, checked as markup and as headless Chromium draws it."""

from __future__ import annotations

import base64
import shutil
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest
from PIL import Image

from hil.rig.html_report import write_html

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PASSED_ROW = (0xD8, 0xF5, 0xD8)
FAILED_ROW = (0xF8, 0xD0, 0xD0)
PLOT_LINE = (0x1F, 0x77, 0xB4)
"""matplotlib's first colour (C0): the tip line and the histogram bars."""


class _Page(HTMLParser):
    """The links, images, summary rows and case sections of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.images: list[str] = []
        self.rows: list[str] = []
        self.sections: list[str] = []
        self.external: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = dict(attrs)
        if tag == "a":
            self.links.append(values["href"] or "")
        elif tag == "img":
            self.images.append(values["src"] or "")
        elif tag == "tr" and values.get("class"):
            self.rows.append(values["class"] or "")
        elif tag == "section":
            self.sections.append(values["id"] or "")
        elif tag in ("script", "link", "iframe"):
            self.external.append(tag)


@pytest.fixture(scope="module")
def report(suite_parallel_2) -> Path:
    result, out = suite_parallel_2
    return write_html(result, out / "html" / "report.html")


def test_the_page_has_the_summary_the_criteria_the_plots_inline_and_relative_links(report, suite_parallel_2):
    result, out = suite_parallel_2
    text = report.read_text()
    page = _Page()
    page.feed(text)
    assert page.sections == ["case0", "case1", "case2"] and not page.external
    assert page.rows[:3] == ["failed", "passed", "passed"]  # the summary table, in collection order
    assert "3 cases: 2 passed, 1 failed, 0 invalid, 0 error" in text
    assert result.cases[0].failures[0].replace(">", "&gt;") in text
    assert text.count("<table class=\"criteria\">") == 3 and "<td>FAIL</td><td>overshoot [%]</td>" in text
    assert len(page.images) == 6  # loop and timing plot per case
    for source in page.images:
        assert source.startswith("data:image/png;base64,")
        assert base64.b64decode(source.split(",", 1)[1]).startswith(PNG_MAGIC)
    files = [link for link in page.links if not link.startswith("#")]
    assert {Path(link).name for link in files} == {"run.mcap", "run.report.md"}
    for link in files:
        assert not link.startswith("/") and link.startswith("../")
        assert (report.parent / unquote(link)).resolve().is_file()
    assert {(report.parent / unquote(link)).resolve() for link in files if link.endswith(".mcap")} == \
           {case.mcap.resolve() for case in result.cases}


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _near(pixels: np.ndarray, colour: tuple[int, int, int], tolerance: int = 6) -> int:
    return int(np.count_nonzero(np.all(np.abs(pixels.astype(int) - colour) <= tolerance, axis=-1)))


def test_headless_chromium_draws_the_table_and_the_plots(report, tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("no chromium here (Debian: apt-get install -y chromium)")
    shot = tmp_path / "report.png"
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([browser, "--no-sandbox", "--headless", "--disable-gpu", "--no-first-run",
                        "--disable-background-networking", "--disable-component-update", "--disable-sync",
                        f"--user-data-dir={profile}", f"--screenshot={shot}", "--window-size=1200,2000",
                        report.absolute().as_uri()], check=True, capture_output=True, timeout=120)
    pixels = np.asarray(Image.open(shot).convert("RGB"))
    assert pixels.shape[:2] == (2000, 1200)
    assert pixels.std() > 10  # not blank, not one colour
    assert _near(pixels, PASSED_ROW) > 1000 and _near(pixels, FAILED_ROW) > 1000  # the coloured table rows
    assert _near(pixels, PLOT_LINE, 20) > 500  # the plots' lines and bars
