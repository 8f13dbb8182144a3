"""The README's commands are the ones the code takes: every ``flexlink …`` command it shows (code blocks and
inline) parses with the real argument parser, every ``python benchmarks/….py`` script exists and knows the
options the README gives it, and the README's two fresh-machine commands are the ones ``.ci/run`` runs."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from hil.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()
SYNOPSIS = re.compile(r"[\[\]|…]|\b(VERB|WHAT|WHY)\b")
"""Usage synopses (``[--opt A|B]``, ``…``, placeholders for words) are not commands to run."""


def _code_block_commands() -> list[str]:
    commands = []
    for block in re.findall(r"```sh\n(.*?)```", README, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            for part in line.split("&&"):
                commands.append(part.strip())
    return commands


def _inline_commands() -> list[str]:
    return [" ".join(m.split()) for m in re.findall(r"`((?:flexlink|python benchmarks/)[^`]*)`", README)]


def _commands(prefix: str) -> list[str]:
    """Commands starting with ``prefix``; a verb named in prose (``flexlink tune``: two words) is not one."""
    found = [c for c in _code_block_commands() + _inline_commands() if c.split(" ", 1)[0].endswith(prefix)]
    return sorted({c for c in found if not SYNOPSIS.search(c) and (prefix != "flexlink" or len(c.split()) > 2)})


FLEXLINK = _commands("flexlink")
BENCHMARKS = [c for c in _commands("python") if c.startswith("python benchmarks/")]


def test_the_readme_shows_commands_to_check():
    assert len(FLEXLINK) >= 10 and len(BENCHMARKS) >= 5


@pytest.mark.parametrize("command", FLEXLINK)
def test_every_flexlink_command_parses(command):
    argv = shlex.split(command)[1:]
    try:
        build_parser().parse_args(argv)
    except SystemExit as stop:
        assert stop.code == 0 and argv[-1] in ("--help", "--version"), f"README command does not parse: {command}"


@pytest.mark.parametrize("command", BENCHMARKS)
def test_every_benchmark_command_names_a_script_and_options_it_has(command):
    words = shlex.split(command)
    script = ROOT / words[1]
    assert script.is_file(), command
    help_text = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True,
                               timeout=120, cwd=ROOT, check=True).stdout
    for option in (w.split("=", 1)[0] for w in words[2:] if w.startswith("--")):
        assert option in help_text, f"{command}: {script.name} has no {option}"


def test_the_fresh_machine_commands_are_the_ones_ci_runs():
    ci = (ROOT / ".ci" / "run").read_text()
    setup, tests = _code_block_commands()[0:3], _code_block_commands()[3:6]
    assert "flexlink hil run" in setup[-1]
    assert " && ".join(tests) in ci
