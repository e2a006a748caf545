"""The one exception type the command line turns into a single line and exit code 2."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input a user can fix: a missing or corrupt file, an impossible value.

    The message says what is wrong, where, and what to do.
    """
