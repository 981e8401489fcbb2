"""Expected failures: each carries the exit code and a message that says what to do."""

from __future__ import annotations


class DoppelError(Exception):
    """A failure the user can act on; the CLI prints its message, no traceback."""

    exit_code = 1


class UsageError(DoppelError):
    """Bad input: an option out of range, a category that does not exist."""

    exit_code = 2


class RemoteError(DoppelError):
    """A server kept failing after every retry, or answered something unusable."""

    exit_code = 3
