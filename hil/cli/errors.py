"""The one error type a CLI verb raises to stop with a message and exit code 2."""


class CliError(Exception):
    """A user-facing command-line error (bad argument combination, missing file)."""
