"""``controllers.piv.PIV`` over N members, in ``PIV.step``'s order:

I = K_ff·r + K_p·e + ∫K_i·e − K_v·v̂,   e = r − y
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from maglev.controllers.batched.blocks import BatchIntegrator, BatchTF, column
from maglev.controllers.piv import PIV


class BatchPIV:
    """N ``PIV``, stepped in ``PIV.step``'s order."""

    def __init__(self, members: Sequence[PIV]):
        self.dt = members[0].dt
        self.velocity = BatchTF([c.velocity for c in members])
        self.integrator = BatchIntegrator([c.integrator for c in members])
        self._kp = column(c.design.kp_A_per_m for c in members)
        self._kv = column(c.design.kv_A_s_per_m for c in members)
        self._kff = column(c.design.kff_A_per_m for c in members)

    def step(self, t_s: float, ref_m: np.ndarray, gap_meas_m: np.ndarray) -> np.ndarray:
        error = ref_m - gap_meas_m
        velocity = self.velocity.step(gap_meas_m)
        return self._kff * ref_m + self._kp * error + self.integrator.step(error) - self._kv * velocity
