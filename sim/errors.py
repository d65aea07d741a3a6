"""The errors a user's input can cause, apart from the bugs that keep their traceback.

A user's input includes their own code: an exception raised inside a user's module (its
innermost frame outside this package) is their input failing, said in one line by
:func:`where`; one raised inside ``maglev`` is a bug of ours and keeps its traceback.
"""

from __future__ import annotations

import contextlib
import os
import traceback
from collections.abc import Iterator
from pathlib import Path

#: this package's folders as the interpreter may name its files: maglev/ as imported, and its
#: layers' own folders (in a checkout maglev/sim is a link to sim/; in a wheel they coincide)
_LAYERS = ("twin", "controllers", "sim", "scenarios")
_OURS = (str(Path(__file__).parent.parent), *(str(Path(__file__).resolve().parent.parent / n) for n in _LAYERS))


class ConfigError(ValueError):
    """Bad input from the user (a setting, a file, a name): one line that names the field,
    the value and what is allowed.  The command line prints it and exits 2."""


def where(error: BaseException) -> str:
    """``Type: message, file.py:line`` of an exception, at its innermost frame (or the file and
    line of a SyntaxError)."""
    text = f"{type(error).__name__}: {' '.join(str(error).split())}"
    if isinstance(error, SyntaxError) and error.filename:
        return f"{type(error).__name__}: {error.msg}, {os.path.basename(error.filename)}:{error.lineno}"
    frames = [f for f in traceback.extract_tb(error.__traceback__) if not f.filename.startswith("<frozen")]
    if frames:
        text += f", {os.path.basename(frames[-1].filename)}:{frames[-1].lineno}"
    return text


def raised_in_user_code(error: BaseException) -> bool:
    """Whether the innermost frame of ``error`` lies outside this package (a user's module)."""
    frames = [f for f in traceback.extract_tb(error.__traceback__) if not f.filename.startswith("<frozen")]
    return bool(frames) and not any(frames[-1].filename.startswith(folder + os.sep) for folder in _OURS)


@contextlib.contextmanager
def in_users_code(what: str) -> Iterator[None]:
    """Around a call into a user's code: an exception it raises in their own module becomes a
    ConfigError "``what`` failed (Type: message, file.py:line)", its cause chained for
    ``--debug``; a ConfigError passes as it is, and one raised in this package stays a bug."""
    try:
        yield
    except ConfigError:
        raise
    except Exception as error:
        if not raised_in_user_code(error):
            raise  # a bug of ours
        raise ConfigError(f"{what} failed ({where(error)})") from error
