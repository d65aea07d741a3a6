"""The errors a user's input can cause, apart from the bugs that keep their traceback.

A user's input includes their own code.  Whose fault an exception is, is decided by the
outermost frame of the user's module in its traceback: an exception that passed through a
user's module (raised there, or below it: in a library it called, or in ``maglev`` called
with what it passed) is their input failing, said in one line by :func:`where`; one whose
traceback holds no frame of a user's module (only ``maglev``'s, the standard library's and
installed packages') is a bug of ours and keeps its traceback.  Any ``BaseException`` but
KeyboardInterrupt, SystemExit and the watchdog's ControllerTimeout counts
(``sim.failure.PASS_THROUGH``).
"""

from __future__ import annotations

import contextlib
import os
import sysconfig
import traceback
from collections.abc import Iterator
from pathlib import Path

#: this package's folders as the interpreter may name its files: maglev/ as imported, and its
#: layers' own folders (in a checkout maglev/sim is a link to sim/; in a wheel they coincide)
_LAYERS = ("twin", "controllers", "sim", "scenarios")
_OURS = (str(Path(__file__).parent.parent), *(str(Path(__file__).resolve().parent.parent / n) for n in _LAYERS))
#: the interpreter's and the installed packages' folders: not a user's module
_LIBRARIES = tuple(
    {path for key, path in sysconfig.get_paths().items() if key in ("stdlib", "platstdlib", "purelib", "platlib")}
)


class ConfigError(ValueError):
    """Bad input from the user (a setting, a file, a name): one line that names the field,
    the value and what is allowed.  The command line prints it and exits 2."""


def where(error: BaseException) -> str:
    """``Type: message, file.py:line`` of an exception, at its innermost frame in a user's
    module, else its innermost frame (or the file and line of a SyntaxError)."""
    text = f"{type(error).__name__}: {' '.join(str(error).split())}"
    if isinstance(error, SyntaxError) and error.filename:
        return f"{type(error).__name__}: {error.msg}, {os.path.basename(error.filename)}:{error.lineno}"
    frames = [f for f in traceback.extract_tb(error.__traceback__) if not f.filename.startswith("<frozen")]
    frames = [f for f in frames if users_module(f.filename)] or frames
    if frames:
        text += f", {os.path.basename(frames[-1].filename)}:{frames[-1].lineno}"
    return text


def users_module(filename: str) -> bool:
    """Whether ``filename`` is a user's module: neither this package's, nor the standard
    library's or an installed package's (nor an interpreter's ``<frozen …>``)."""
    if filename.startswith("<frozen"):
        return False
    return not any(filename.startswith(folder + os.sep) for folder in (*_OURS, *_LIBRARIES))


def raised_in_user_code(error: BaseException) -> bool:
    """Whether ``error``'s traceback passes through a user's module (its outermost such frame
    decides: module docstring)."""
    return any(users_module(f.filename) for f in traceback.extract_tb(error.__traceback__))


@contextlib.contextmanager
def in_users_code(what: str) -> Iterator[None]:
    """Around a call into a user's code: any exception it raises through their own module
    (module docstring) becomes a ConfigError "``what`` failed (Type: message, file.py:line)",
    its cause chained for ``--debug``; a ConfigError passes as it is, KeyboardInterrupt,
    SystemExit and the watchdog's ControllerTimeout pass, and one raised in this package
    alone stays a bug."""
    from maglev.controllers.watchdog import ControllerTimeout

    try:
        yield
    except (ConfigError, KeyboardInterrupt, SystemExit, ControllerTimeout):
        raise
    except BaseException as error:
        if not raised_in_user_code(error):
            raise  # a bug of ours
        raise ConfigError(f"{what} failed ({where(error)})") from error
