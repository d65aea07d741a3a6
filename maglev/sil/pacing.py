"""Real-time pacing: the wall-clock schedule of the ticks, and the loop callback that keeps it.

Tick k is due at t_wall(k) = t_0 + k·T on the monotonic clock (``time.monotonic``), t_0 being
the moment tick 0's reply arrived (tick 0 is the handshake: ``remote``).  After tick k − 1 the
loop sleeps until t_wall(k); the tick's lateness is

    λ_k = (wake-up time) − t_wall(k) ≥ 0

and the tick jitter is the standard deviation of the interval between successive tick
starts.  A tick found more than one period late is an *overrun*: the schedule is re-based
(t_0 moves by λ_k) instead of running the missed ticks back to back, so the controller never
sees a burst.
"""

from __future__ import annotations

import time
from array import array

from maglev.sim.loop import STOP


class TickClock:
    """The real-time schedule of one run (module docstring); ``lateness_s[i]`` is tick i + 1's
    λ and ``starts_s[k]`` tick k's start on the monotonic clock [s]."""

    def __init__(self, period_s: float):
        self.period_s = period_s
        self._origin_s: float | None = None
        self.overruns = 0
        self.lateness_s = array("d")
        self.starts_s = array("d")

    def start(self) -> None:
        """The schedule starts now (tick 0's reply has arrived)."""
        self._origin_s = time.monotonic()
        self.starts_s.append(self._origin_s)

    def due_s(self, k: int) -> float:
        """t_wall(k) on the monotonic clock [s]."""
        if self._origin_s is None:
            raise RuntimeError("TickClock.due_s() before start()")
        return self._origin_s + k * self.period_s

    def wait_for(self, k: int) -> None:
        """Sleep until tick k is due; record its lateness; re-base after an overrun."""
        if self._origin_s is None:
            return
        due = self.due_s(k)
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        now = time.monotonic()
        late = now - due
        self.lateness_s.append(late)
        self.starts_s.append(now)
        if late > self.period_s:
            self.overruns += 1
            self._origin_s += late


class Pacer:
    """The loop's ``on_tick(plant, k)``: ends the run (``sim.loop.STOP``) on a stop request or
    a lost controller, and otherwise, in real time, waits until tick k is due (and ends the run
    if a stop was requested meanwhile, rather than starting a tick it would interrupt)."""

    def __init__(self, remote, clock: TickClock | None = None, stop=None):
        self.remote = remote
        self.clock = clock
        self.stop = stop

    def __call__(self, plant, k: int):
        if self.remote.lost or (self.stop is not None and self.stop.requested):
            return STOP
        if self.clock is not None:
            self.clock.wait_for(k)
            if self.stop is not None and self.stop.requested:
                return STOP
        return None
