"""User errors of the command line: one clear line on stderr and exit code 2."""

from __future__ import annotations


class UsageError(Exception):
    """Bad input a user can fix (unknown name, out-of-range value, malformed file)."""


EXIT_USAGE = 2
