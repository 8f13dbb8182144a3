"""The argument parser of every ``flexlink`` verb: argparse's, with usage errors that point the way.

``Parser`` is the class of the top-level parser and (argparse passes it on) of every sub-command's.
Each parser refuses the arguments it does not know itself, so the error shows the usage of the
(sub-)command they were given to — ``flexlink hil run --duraton-s 5`` gets ``hil run``'s usage, not
``flexlink``'s — and names the closest valid spelling (``difflib.get_close_matches``): of an option
(``did you mean --duration-s?``) or of a choice such as the verb (``did you mean sim?``). Both end
with argparse's exit status 2 (``hil.core.errors.EXIT_USAGE``).
"""

from __future__ import annotations

import argparse
import difflib
from collections.abc import Iterable, Sequence
from typing import Any

SUGGESTIONS_MAX = 3
"""At most this many close spellings per mistyped word."""


def close_matches(word: str, candidates: Iterable[str]) -> list[str]:
    """The spellings in ``candidates`` closest to ``word``, best first (at most ``SUGGESTIONS_MAX``); the
    leading dashes of options do not count as alike (``--lenght-m`` is not close to ``--weights``)."""
    by_name = {candidate.lstrip("-"): candidate for candidate in candidates}
    return [by_name[name] for name in difflib.get_close_matches(word.lstrip("-"), list(by_name), n=SUGGESTIONS_MAX)]


def did_you_mean(matches: list[str]) -> str:
    """``did you mean A?``, ``did you mean A or B?`` (empty without matches)."""
    if not matches:
        return ""
    return "did you mean " + (matches[0] if len(matches) == 1 else f"{', '.join(matches[:-1])} or {matches[-1]}") + "?"


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose unknown arguments and invalid choices name the closest valid ones."""

    def parse_known_args(self, args: Sequence[str] | None = None,
                         namespace: argparse.Namespace | None = None) -> tuple[argparse.Namespace, list[str]]:
        """As argparse, but an argument this parser does not know is its own usage error (never returned)."""
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(self._unrecognized(extras))
        return namespace, extras

    def _unrecognized(self, extras: list[str]) -> str:
        """``unrecognized arguments: ...``, with the closest options for each mistyped one."""
        message = f"unrecognized arguments: {' '.join(extras)}"
        options = [option for option in self._option_string_actions if option.startswith("--")]
        hints = []
        for word in extras:
            if word.startswith("-") and (matches := close_matches(word.split("=", 1)[0], options)):
                hints.append((word.split("=", 1)[0], did_you_mean(matches)))
        if len(hints) == 1:
            return f"{message}; {hints[0][1]}"
        return "; ".join([message, *(f"{word}: {hint}" for word, hint in hints)])

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        """As argparse, with the closest choices in the message of an invalid one."""
        choices = action.choices
        if choices is None or value in choices or not isinstance(value, str):
            super()._check_value(action, value)
            return
        matches = close_matches(value, (str(choice) for choice in choices))
        listed = ", ".join(repr(choice) for choice in choices)
        hint = f"; {did_you_mean(matches)}" if matches else ""
        raise argparse.ArgumentError(action, f"invalid choice: {value!r}{hint} (choose from {listed})")
