"""``controllers.current.CurrentLoop`` over N members, in its arithmetic:

e = clip(I_cmd, I_low, I_high) − I_meas,   V = clip(K_p·e + ∫K_i·e, −V_max, V_max)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from maglev.controllers.batched.blocks import BatchIntegrator, column, saturate
from maglev.controllers.current import CurrentLoop


class BatchCurrentLoop:
    """N ``CurrentLoop`` (PI, command limit, clamped integrator, ±V rail), from their present state."""

    def __init__(self, loops: Sequence[CurrentLoop]):
        self.dt = loops[0].dt
        self._kp = column(loop.design.kp_V_per_A for loop in loops)
        self._low = column(loop.current_limits_A[0] for loop in loops)
        self._high = column(loop.current_limits_A[1] for loop in loops)
        self._limit = column(loop.voltage_limit_V for loop in loops)
        self.integrator = BatchIntegrator([loop.integrator for loop in loops])

    def load(self, which, loops: Sequence[CurrentLoop]) -> None:
        """Members ``which`` take over the integrator states of ``loops`` (same gains) as they stand."""
        for i, loop in zip(which, loops):
            self.integrator.state[i] = loop.integrator.state

    def step(self, current_cmd_A: np.ndarray, current_meas_A: np.ndarray) -> np.ndarray:
        error = saturate(current_cmd_A, self._low, self._high) - current_meas_A
        limit = self._limit
        return saturate(self._kp * error + self.integrator.step(error), -limit, limit)
