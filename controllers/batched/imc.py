"""``controllers.imc.ConventionalIMC`` (Fig. 1) over N members, in its order:

e = y − G̃·u delayed by θ,   u = Q(r − e)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from maglev.controllers.batched.blocks import BatchDelay, BatchTF, column
from maglev.controllers.imc import ConventionalIMC


class BatchIMC:
    """N ``ConventionalIMC`` (Fig. 1), stepped in its order."""

    def __init__(self, members: Sequence[ConventionalIMC]):
        self.dt = members[0].dt
        self._gap = column(c.operating_gap_m for c in members)
        self._current = column(c.operating_current_A for c in members)
        self.q = BatchTF([c.q for c in members])
        self.model = BatchTF([c.model for c in members])
        self.model_delay = BatchDelay([c.model_delay for c in members])

    def step(self, t_s: float, ref_m: np.ndarray, gap_meas_m: np.ndarray) -> np.ndarray:
        y = gap_meas_m - self._gap
        r = ref_m - self._gap
        e = y - self.model_delay.step(self.model.peek())
        u = self.q.step(r - e)
        self.model.step(u)
        return self._current + u
