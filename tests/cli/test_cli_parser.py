"""Usage errors (``hil.cli._parser``): a mistyped option or verb gets the usage of the (sub-)command it
was given to and one error line naming the closest valid spelling, exit 2; valid command lines parse
as before."""

from __future__ import annotations

import pytest

from hil.cli import build_parser, main
from hil.cli._parser import close_matches, did_you_mean


def _usage_error(argv: list[str], capsys) -> tuple[list[str], str]:
    """(the usage lines, the one error line) of a command line argparse refuses with exit 2."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    errors = [line for line in lines if ": error: " in line]
    assert len(errors) == 1 and lines[-1] == errors[0], captured.err
    return lines[:-1], errors[0]


@pytest.mark.parametrize("argv, prog, error", [
    (["hil", "run", "--duraton-s", "5"], "flexlink hil run",
     "unrecognized arguments: --duraton-s 5; did you mean --duration-s?"),
    (["sim", "--lenght-m", "0.4"], "flexlink sim", "unrecognized arguments: --lenght-m 0.4; did you mean --length-m?"),
    (["sim", "--lenght-m=0.4"], "flexlink sim", "unrecognized arguments: --lenght-m=0.4; did you mean --length-m?"),
    (["deploy", "run", "--hub-angle-limit", "1", "--jsn"], "flexlink deploy run",
     "unrecognized arguments: --jsn; did you mean --json?"),
    (["--debgu", "sim"], "flexlink", "unrecognized arguments: --debgu; did you mean --debug?"),
    (["sim", "surplus"], "flexlink sim", "unrecognized arguments: surplus"),
], ids=["hil-run", "sim", "sim-equals", "deploy-run", "top-level", "no-suggestion"])
def test_a_mistyped_option_gets_its_verbs_usage_and_the_closest_option(argv, prog, error, capsys) -> None:
    usage, line = _usage_error(argv, capsys)
    assert usage[0].startswith(f"usage: {prog} [-h]")
    assert line == f"{prog}: error: {error}"


def test_several_mistyped_options_each_get_their_suggestion(capsys) -> None:
    _, line = _usage_error(["sim", "--lenght-m", "0.4", "--duraton-s", "3"], capsys)
    assert line == ("flexlink sim: error: unrecognized arguments: --lenght-m 0.4 --duraton-s 3; "
                    "--lenght-m: did you mean --length-m?; --duraton-s: did you mean --duration-s?")


@pytest.mark.parametrize("argv, prog, error", [
    (["sym"], "flexlink", "argument VERB: invalid choice: 'sym'; did you mean sim? (choose from 'analyze', "),
    (["hil", "rnu"], "flexlink hil", "argument ACTION: invalid choice: 'rnu'; did you mean run? (choose from 'run', 'suite')"),
    (["deploy", "chek"], "flexlink deploy", "argument ACTION: invalid choice: 'chek'; did you mean check? "),
    (["hil", "run", "--timing", "lockstp"], "flexlink hil run",
     "argument --timing: invalid choice: 'lockstp'; did you mean lockstep? (choose from 'realtime', 'lockstep')"),
    (["sim", "--controller", "zzz"], "flexlink sim", "argument --controller: invalid choice: 'zzz' (choose from "),
], ids=["verb", "action", "deploy-action", "option-choice", "no-suggestion"])
def test_a_mistyped_verb_or_choice_names_the_closest(argv, prog, error, capsys) -> None:
    usage, line = _usage_error(argv, capsys)
    assert usage[0].startswith(f"usage: {prog} [-h]")
    assert line.startswith(f"{prog}: error: {error}"), line


def test_close_matches_ignore_the_dashes_and_put_the_best_first() -> None:
    assert close_matches("--lenght-m", ["--weights", "--length-m"]) == ["--length-m"]
    assert close_matches("export_c", ["export-c", "export-log", "sim"])[0] == "export-c"
    assert close_matches("zzz", ["--json"]) == []
    assert did_you_mean(["a"]) == "did you mean a?"
    assert did_you_mean(["a", "b", "c"]) == "did you mean a, b or c?"
    assert did_you_mean([]) == ""


@pytest.mark.parametrize("argv", [
    ["hil", "run", "--duration-s", "5", "--timing", "lockstep"],
    ["sim", "--length-m=0.4", "--json"],
    ["--debug", "deploy", "check", "--drive", "cia402", "--listen-s", "1"],
    ["sim", "--dur", "2"],  # argparse's unique prefixes still work
])
def test_valid_command_lines_parse(argv) -> None:
    args = build_parser().parse_args(argv)
    assert args.verb == argv[1 if argv[0] == "--debug" else 0]


def test_a_node_verb_builds_its_own_parser_without_the_plotting_and_study_code():
    """``flexlink plant`` / ``controller`` are the HIL run's node processes: their start-up is the run's."""
    import subprocess
    import sys

    probe = ("import sys; from hil.cli import build_parser; parser = build_parser({argv!r}); "
             "print(sorted(parser._subparsers._group_actions[0].choices), 'matplotlib' in sys.modules)")
    for verb in ("plant", "controller"):
        out = subprocess.run([sys.executable, "-c", probe.format(argv=[verb])], capture_output=True, text=True,
                             check=True).stdout.split("] ")
        assert out == [f"['{verb}'", "False\n"]
    everything = subprocess.run([sys.executable, "-c", probe.format(argv=["--help-me"])], capture_output=True,
                                text=True, check=True).stdout
    from hil.cli import VERBS

    assert everything.startswith(str(sorted(VERBS)))
