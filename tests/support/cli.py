"""The ``maglev`` command as a user runs it: in a child process (``python -m maglev``), for what
only a process shows (signals, exit paths, a fresh interpreter), and in this process through the
command's entry function (:func:`in_process`: the same parser, the same exit codes and lines,
without an interpreter's start), for everything else: refusals and options above all.  The
``maglev_cli`` fixture is this module's functions."""

from __future__ import annotations

import contextlib
import fcntl
import io
import os
import pty
import select
import struct
import subprocess
import sys
import termios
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


class OnATerminal:
    """``maglev ARGS…`` with its stderr on a pseudo-terminal, as at a user's shell (a command
    draws its progress bar there only, never into a pipe); stdout is discarded."""

    def __init__(self, *args, cwd=None, preexec_fn: Callable[[], object] | None = None):
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))  # 80 columns: a bar's width
        self.proc = subprocess.Popen(
            argv(args), cwd=cwd, stdout=subprocess.DEVNULL, stderr=slave, preexec_fn=preexec_fn
        )
        os.close(slave)
        self._master, self.seen = master, ""

    def read(self, timeout_s: float = 1.0) -> str:
        """What reached the terminal since the last read (up to ``timeout_s`` of waiting); ''
        once nothing more can come."""
        if not select.select([self._master], [], [], timeout_s)[0]:
            return ""
        try:
            text = os.read(self._master, 4096).decode(errors="replace")
        except OSError:  # EIO: the command's end of the terminal is closed
            return ""
        self.seen += text
        return text

    def finish(self, timeout_s: float) -> tuple[int, str]:
        """The exit code, and all it wrote to the terminal."""
        code = self.proc.wait(timeout_s)
        while self.read(0.2):
            pass
        os.close(self._master)
        return code, self.seen


def in_process(*args, cwd=None) -> subprocess.CompletedProcess:
    """``maglev ARGS…`` through ``maglev.cli.main`` in this process, in ``cwd``: its exit code
    and what it printed, as :func:`maglev` returns them (argparse's own exit included)."""
    from maglev.cli import main

    out, err, here, path, modules = io.StringIO(), io.StringIO(), os.getcwd(), list(sys.path), set(sys.modules)
    if cwd is not None:
        os.chdir(cwd)
    sys.path.insert(0, os.getcwd())  # as python -m puts the working directory first: a user's module there
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as stop:  # argparse: --help, a usage error
                code = stop.code if isinstance(stop.code, int) else 2
    finally:
        directory = os.getcwd() + os.sep
        os.chdir(here)
        sys.path[:] = path
        for name in set(sys.modules) - modules if cwd is not None else ():
            # a user's modules of the case's own directory: the next case has its own
            file = getattr(sys.modules[name], "__file__", None) or ""
            if file.startswith(directory) and not file.startswith(sys.prefix + os.sep):
                del sys.modules[name]
        if cwd is not None:  # and what the registry resolved from them
            from maglev.sim import registry

            registry._resolve_cached.cache_clear()
    return subprocess.CompletedProcess(["maglev", *map(str, args)], code, out.getvalue(), err.getvalue())
