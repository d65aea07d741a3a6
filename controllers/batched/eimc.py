"""``controllers.eimc.EIMC`` (Fig. 3) over N members, in ``EIMC.step``'s arithmetic:

y_m = G*·u_m delayed by θ,  e = y − y_m,  u_m = K1(r − e) − K0(y_m0),  u = u_m − K2(e) − K3(y)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from maglev.controllers.batched.blocks import BatchDelay, BatchTF, column
from maglev.controllers.eimc import EIMC


class BatchEIMC:
    """N ``EIMC`` (Fig. 3), stepped in ``EIMC.step``'s arithmetic.  The filters that can step
    together do, as one batch of 3N (K1, K0, K2: first order, inputs known once e is) and one
    of 2N (G*, K3: second order, inputs known once u_m is); the filters are independent, so
    the order they update in changes nothing."""

    def __init__(self, members: Sequence[EIMC]):
        self.dt = members[0].dt
        self.n = n = len(members)
        self._gap = column(c.operating_gap_m for c in members)
        self._current = column(c.operating_current_A for c in members)
        self.first = BatchTF([c.k1 for c in members] + [c.k0 for c in members] + [c.k2 for c in members])
        self.second = BatchTF([c.g_star for c in members] + [c.k3 for c in members])
        if self.first.order != 1 or self.second.order != 2:
            raise ValueError("BatchEIMC: K0–K2 must be first order, G* and K3 second")
        self.model_delay = BatchDelay([c.model_delay for c in members])
        self._n2 = 2 * n

    def step(self, t_s: float, ref_m: np.ndarray, gap_meas_m: np.ndarray) -> np.ndarray:
        n = self.n
        y = gap_meas_m - self._gap
        r = ref_m - self._gap
        y_m0 = self.second.z[0][:n]  # G*.peek()
        y_m = self.model_delay.step(y_m0)
        e = y - y_m
        out = self.first.step(np.concatenate((r - e, y_m0, e)))  # K1(r − e), K0(y_m0), K2(e)
        u_m = out[:n] - out[n : self._n2]
        k3 = self.second.step(np.concatenate((u_m, y)))[n:]  # G*(u_m), K3(y)
        u = u_m - out[self._n2 :] - k3
        return self._current + u
