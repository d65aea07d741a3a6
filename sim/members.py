"""A batch's controllers: one vectorised law for all members, or one object per member.

``batch_controller(controllers, limits)`` is the built-in law's batch
(``controllers.batched.BATCHES``) when every member's controller is exactly that type, and
:class:`PerMember` otherwise: each member's own object, stepped in turn behind the same
interface (a user's controller: slower, but correct).  A member's step that fails is that
member's failure, in ``sim.failure``'s words, exactly as its single run (``sim.loop``) reports
it; the others go on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from maglev.controllers.batched import BATCHES
from maglev.controllers.watchdog import StepWatchdog
from maglev.sim.failure import Failure, as_command, passes, raised, returned


class PerMember:
    """One scalar controller per member behind the batch interface (any controller).

    A member whose step fails (``sim.failure``) gets NaN, and ``errors[i]`` is its failure (the
    run's message, the error).  ``with batch.watchdog:`` around the loop stops a member's step
    that never returns (``controllers.watchdog``: checked as often as the smallest limit
    needs, each step against its member's own limit)."""

    def __init__(self, members: Sequence, time_limit_s: float | Sequence[float] = math.inf):
        self.members = list(members)
        self.dt = self.members[0].dt
        limits = [time_limit_s] * len(self.members) if isinstance(time_limit_s, (int, float)) else time_limit_s
        self.time_limit_s = list(limits)
        self.errors: dict[int, Failure] = {}
        self.watchdog = StepWatchdog(min(self.time_limit_s), callers=(PerMember.step.__code__,))

    def step(self, t_s: float, ref_m: np.ndarray, gap_meas_m: np.ndarray, active: np.ndarray | None = None):
        out = np.full(len(self.members), math.nan)
        refs, gaps = ref_m.tolist(), gap_meas_m.tolist()
        watchdog = self.watchdog
        perf_counter, started, inf = time.perf_counter, watchdog.started, math.inf
        for i, controller in enumerate(self.members):
            if (active is not None and not active[i]) or i in self.errors:
                continue
            watchdog.limit_s = limit = self.time_limit_s[i]
            try:
                started[0] = asked = perf_counter()
                value = controller.step(t_s, refs[i], gaps[i])
                took = perf_counter() - asked
                started[0] = inf
            except BaseException as failure:  # the member's failure ends its run only
                started[0] = inf
                if passes(failure, self.watchdog):
                    raise
                self.errors[i] = raised(failure, limit)
                continue
            command = value if type(value) is float else as_command(value)
            bad = returned(value, command, took, limit)
            if bad is not None:
                self.errors[i] = bad
            else:
                out[i] = command
        return out


def batch_controller(controllers: Sequence, time_limit_s: float | Sequence[float] = math.inf):
    """The batch of ``controllers`` (each at the state it is in): vectorised when all are of
    one built-in type (exactly that type: a subclass may change the law), else ``PerMember``."""
    kinds = {type(c) for c in controllers}
    if len(kinds) == 1:
        batch = BATCHES.get(kinds.pop())
        if batch is not None:
            try:
                return batch(controllers)
            except ValueError:  # orders that differ: one object per member still works
                pass
    return PerMember(controllers, time_limit_s)


__all__ = ["PerMember", "batch_controller"]
