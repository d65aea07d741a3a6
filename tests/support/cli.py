"""The ``maglev`` command as a user runs it, in a child process (``python -m maglev``): the one
way the tests run the command line (the ``maglev_cli`` fixture is the same object)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable

#: no command of the suite takes this long; one that does has hung
TIMEOUT_S = 300.0


def argv(args) -> list[str]:
    return [sys.executable, "-m", "maglev", *map(str, args)]


def maglev(*args, cwd=None, env=None, timeout_s: float = TIMEOUT_S) -> subprocess.CompletedProcess:
    """Run ``maglev ARGS…`` to its end; its exit code and text output."""
    return subprocess.run(argv(args), cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s)


def start(*args, cwd=None, env=None, preexec_fn: Callable[[], object] | None = None) -> subprocess.Popen:
    """Start ``maglev ARGS…``; the running process, its output piped as text."""
    return subprocess.Popen(
        argv(args), cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=preexec_fn
    )
