"""The errors a user's input can cause, apart from the bugs that keep their traceback."""

from __future__ import annotations


class ConfigError(ValueError):
    """Bad input from the user (a setting, a file, a name): one line that names the field,
    the value and what is allowed.  The command line prints it and exits 2."""
