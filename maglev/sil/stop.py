"""SIGINT and SIGTERM as a request to stop, not an exception: the run ends at the next tick,
with its outputs written.

Inside ``with StopRequest() as stop``, either signal sets ``stop.signal`` (its name) and makes
``stop.fileno()`` readable, so a ``select`` that includes it returns at once instead of
sleeping through a long wait (a silent lock-step controller, a twin waiting for its first
controller).  Python writes a byte there for *every* signal it catches, not only these two (the
step watchdog's SIGALRM, a SIGCHLD): a waiter drains it on every wake (:meth:`StopRequest.drain`)
and reads ``requested`` again, or its waits would return at once from then on.  Outside the main
thread (where Python delivers signals) it installs nothing and ``fileno()`` is None.  The
previous handlers and wakeup descriptor are restored on exit.
"""

from __future__ import annotations

import signal
import socket
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Literal, TypeAlias

if TYPE_CHECKING:
    from types import FrameType

#: What ``signal.signal`` installs and returns: a handler, SIG_DFL or SIG_IGN, or None (not
#: installed from Python)
Handler: TypeAlias = "Callable[[int, FrameType | None], object] | int | signal.Handlers | None"

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """The stop request of one serving session (module docstring)."""

    def __init__(self):
        self.signal: str | None = None
        self._signum: int | None = None
        self._reader: socket.socket | None = None
        self._writer: socket.socket | None = None
        self._previous: dict[int, Handler] = {}
        self._previous_fd = -1

    @property
    def requested(self) -> bool:
        return self.signal is not None

    @property
    def exit_code(self) -> int:
        """128 + the signal's number, the shell's convention for a run a signal ended; 0 if none did."""
        return 0 if self._signum is None else 128 + self._signum

    def fileno(self) -> int | None:
        return None if self._reader is None else self._reader.fileno()

    def drain(self) -> None:
        """Empty the wakeup descriptor (it holds one byte per signal delivered)."""
        if self._reader is not None:
            try:
                while self._reader.recv(64):
                    pass
            except (BlockingIOError, InterruptedError):
                pass

    def _handle(self, signum, frame) -> None:
        self._signum = signum
        self.signal = signal.Signals(signum).name

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is not threading.main_thread():
            return self
        self._reader, self._writer = socket.socketpair()
        for end in (self._reader, self._writer):
            end.setblocking(False)
        self._previous_fd = signal.set_wakeup_fd(self._writer.fileno(), warn_on_full_buffer=False)
        self._previous = {signum: signal.signal(signum, self._handle) for signum in SIGNALS}
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        if self._reader is None:
            return False
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        signal.set_wakeup_fd(self._previous_fd)
        for end in (self._reader, self._writer):
            if end is not None:  # both are set together
                end.close()
        self._reader = self._writer = None
        return False
