"""ProgressBar: silent off a TTY and before the delay, draws a finished bar when forced."""

import io

from hil.core.progress import BAR_WIDTH, ProgressBar, render


def test_render_fills_in_proportion():
    line = render("sim", 25, 100)
    assert line.count("#") == BAR_WIDTH // 4 and line.count("-") == BAR_WIDTH - BAR_WIDTH // 4
    assert " 25%" in line and "25/100" in line


def test_not_a_tty_stays_silent():
    stream = io.StringIO()
    bar = ProgressBar(stream=stream, delay_s=0.0)
    for k in range(1, 11):
        bar(k, 10)
    assert stream.getvalue() == "" and not bar.drawn


def test_short_run_stays_silent_even_when_forced():
    stream = io.StringIO()
    bar = ProgressBar(stream=stream, delay_s=3600.0, force=True)
    for k in range(1, 11):
        bar(k, 10)
    assert stream.getvalue() == ""


def test_forced_bar_ends_complete_with_one_newline():
    stream = io.StringIO()
    bar = ProgressBar("run", stream=stream, delay_s=0.0, force=True)
    for k in range(1, 1001):
        bar(k, 1000)
    text = stream.getvalue()
    assert text.endswith("\r" + render("run", 1000, 1000) + "\n")
    assert text.count("\n") == 1
    assert text.count("\r") < 1000  # redraws are throttled
