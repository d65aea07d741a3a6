"""A wall-clock limit on one controller step, for a step that never returns.

    a step that began at t_a and is still running at t > t_a + limit_s  →  ControllerTimeout,
    raised inside the step (so its run ends with status controller_error)

The loop marks each step: ``started[0] = perf_counter()`` before the call and ``math.inf``
after it (two list stores a tick).  While the watchdog is entered, a periodic ``SIGALRM``
(``signal.setitimer``, every ``limit_s / 4`` but at most 100 times a second) compares the mark
with the clock; once a step has overrun, the handler raises :class:`ControllerTimeout` in the
main thread, which is inside the step, and the loop reports it.  It raises again at every
check for as long as the step stays overdue (a step that catches the first and goes on is
stopped by the next), but never in the frames of the loop that called the step (the one
that entered the watchdog, and the ``callers`` it names): there the step is over, and the
loop is about to clear its mark.  A step is stopped between
``limit_s`` and ``1.25·limit_s`` (or ``limit_s`` + 10 ms) after it began.

Limits, stated:

- Signals reach the main thread only: in another thread (a Dask worker's, a user's) the
  watchdog is off, and a step's time is checked when it returns.
- A step stuck inside C code that never returns to the interpreter (a blocking call that
  retries on EINTR in C) is not interrupted; pure-Python loops, ``time.sleep`` and socket
  waits are.
- An interval timer the caller had armed (a test harness's own limit) keeps its time: its
  handler runs when it is due, and on exit its timer is re-armed with what is left.

:class:`ControllerTimeout` is a ``BaseException``, so a controller's own ``except Exception``
cannot swallow it (as with ``KeyboardInterrupt``).
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time

#: one controller step longer than this is a failed controller by default [s] (1000 periods at
#: 1 kHz: a controller that slow could never run on the rig)
DEFAULT_LIMIT_S = 1.0
#: the watchdog's checks are at least this far apart [s], and at most (a limit beyond a day is
#: checked hourly: an interval timer takes no more than the platform's time_t)
MIN_PERIOD_S, MAX_PERIOD_S = 0.01, 3600.0


class ControllerTimeout(BaseException):
    """A controller step overran its limit ``limit_s``; ``ran_s`` is how long it had run [s]
    (not in its text: the text says what failed, the same wherever the check came)."""

    def __init__(self, limit_s: float, ran_s: float):
        super().__init__(f"the step did not return within {limit_s:g} s")
        self.limit_s, self.ran_s = limit_s, ran_s


def overrun_message(limit_s: float) -> str:
    """The run's message for a step the watchdog stopped (the same for every run that stops
    there: when the watchdog's check came is not the controller's failure)."""
    return f"one controller step did not return within {limit_s:g} s (controller_time_limit_s)"


class StepWatchdog:
    """``with StepWatchdog(limit_s) as watch:`` arms the check; the loop writes each step's
    start into ``watch.started[0]`` and ``math.inf`` after it (module docstring).  A loop may
    lower or raise ``limit_s`` for each step (a batch's members' own limits): the checks keep
    the period the limit had at entry."""

    def __init__(self, limit_s: float, callers: tuple = ()):
        self.limit_s = float(limit_s)
        self.started = [math.inf]
        self._callers = set(callers)  # the code of the frames that call the steps
        #: what the caller's own SIGALRM handler raised (not the step's failure: it goes on up)
        self.passing: BaseException | None = None
        self._armed = False
        self._outer: tuple[float, float] | None = None
        self._old_handler: signal._HANDLER = None

    def __enter__(self) -> StepWatchdog:
        usable = (
            hasattr(signal, "setitimer")
            and math.isfinite(self.limit_s)
            and threading.current_thread() is threading.main_thread()
        )
        if not usable:
            return self
        self._callers.add(sys._getframe(1).f_code)  # the loop that entered: it calls the steps
        period = min(max(self.limit_s / 4, MIN_PERIOD_S), MAX_PERIOD_S)
        self._old_handler = signal.signal(signal.SIGALRM, self._alarm)
        delay, interval = signal.setitimer(signal.ITIMER_REAL, period, period)
        self._outer = (time.monotonic() + delay, interval) if delay > 0 else None
        self._armed = True
        return self

    def _alarm(self, signum, frame) -> None:
        now = time.monotonic()
        if self._outer is not None and now >= self._outer[0]:
            self._outer_due(signum, frame)
        ran = time.perf_counter() - self.started[0]
        if ran > self.limit_s and (frame is None or frame.f_code not in self._callers):
            raise ControllerTimeout(self.limit_s, ran)

    def _outer_due(self, signum, frame) -> None:
        """The caller's own timer came due while ours ran: its handler, as if it had fired."""
        deadline, interval = self._outer  # type: ignore[misc]
        self._outer = (deadline + interval, interval) if interval > 0 else None
        handler = self._old_handler
        if callable(handler):
            try:
                handler(signum, frame)
            except BaseException as error:  # the caller's own: it passes through the step's capture
                self.passing = error
                raise
        elif handler == signal.SIG_DFL:  # SIGALRM's default action: the process ends
            self.__exit__(None, None, None)
            os.kill(os.getpid(), signal.SIGALRM)

    def __exit__(self, *exc) -> None:
        if not self._armed:
            return
        self._armed = False
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, self._old_handler if self._old_handler is not None else signal.SIG_DFL)
        if self._outer is not None:
            deadline, interval = self._outer
            signal.setitimer(signal.ITIMER_REAL, max(deadline - time.monotonic(), 1e-6), interval)
            self._outer = None


__all__ = ["DEFAULT_LIMIT_S", "MAX_PERIOD_S", "MIN_PERIOD_S", "ControllerTimeout", "StepWatchdog", "overrun_message"]
