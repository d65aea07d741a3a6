"""Child processes that end with their parent, on every exit path.

- :func:`die_with_parent` is a ``preexec_fn``: the kernel sends the child SIGTERM when its
  parent dies, however it dies (SIGKILL included; Linux's ``PR_SET_PDEATHSIG``).
- :func:`worker_init` is a process pool's initializer: the same, with the signal handlers a
  forked worker inherits put back to the defaults (SIGTERM kills it) and Ctrl-C left to the
  parent, which cancels the work.
- :func:`signals_end_the_run` turns SIGTERM and SIGHUP in the parent into ``SystemExit``, so
  that ``with`` blocks and ``finally`` clauses stop the children and finish the outputs, as
  Ctrl-C (SIGINT, ``KeyboardInterrupt``) does.
"""

from __future__ import annotations

import contextlib
import ctypes
import signal
import sys

PR_SET_PDEATHSIG = 1
#: the exit status of a run ended by a signal: 128 + the signal's number, as a shell reports it
_SIGNALLED = {signal.SIGTERM: 128 + signal.SIGTERM, signal.SIGHUP: 128 + signal.SIGHUP}


def die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent dies (Linux; elsewhere nothing)."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def worker_init() -> None:
    """In a pool's worker: default SIGTERM/SIGHUP, SIGINT ignored, SIGTERM when the parent dies."""
    for number in _SIGNALLED:
        signal.signal(number, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()


@contextlib.contextmanager
def signals_end_the_run():
    """SIGTERM and SIGHUP raise SystemExit(128 + signal) inside the block; restored after."""

    def stop(number, frame):
        raise SystemExit(_SIGNALLED[number])

    previous = {number: signal.signal(number, stop) for number in _SIGNALLED}
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
