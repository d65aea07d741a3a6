"""``controllers.lqr.LQR`` over N members (one chain order), in ``LQR.step``'s arithmetic:

    x = x̂ + M(y − C·x̂),  u = N_u·r − K_x(x − N_x·r) − K_q·q,  q ← q + T(r − y) unless clamped,
    x̂ ← A·x + B·clip(u)   (+ G·(clip_V(V) − V) where the rail binds and the filter clips, |y| < its band)

with V = C_V·x + D_V·clip(u) off the post, the rail's anti-windup (``controllers.lqr.VoltageRail``).

Its matrix products are sums in the order the scalar law's BLAS calls add them, checked on
each member's own matrices (``_check_sums``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from maglev.controllers.batched.blocks import column
from maglev.controllers.lqr import LQR


class BatchLQR:
    """N ``LQR`` (one chain order).  Its matrix products are sums in the order the scalar
    law's BLAS calls add them (a dot product left to right; a matrix-vector product as the
    even-indexed terms plus the odd ones), checked at construction on each member's own
    matrices: a library that sums otherwise raises ValueError (``batch_controller`` then runs
    one object per member)."""

    def __init__(self, members: Sequence[LQR]):
        orders = {c.design.A.shape[0] for c in members}
        if len(orders) != 1:
            raise ValueError(f"BatchLQR: the members' chain orders differ: {sorted(orders)}")
        self.dt = members[0].dt
        self._dt = column(c.dt for c in members)
        self._gap = column(c.operating_gap_m for c in members)
        self._current = column(c.operating_current_A for c in members)
        self._low = column(c.current_limits_A[0] - c.operating_current_A for c in members)
        self._high = column(c.current_limits_A[1] - c.operating_current_A for c in members)
        designs = [c.design for c in members]  # what LQR.step reads: its design's matrices

        def stack(rows) -> np.ndarray:
            return np.stack(list(rows), axis=-1)

        self._A = stack(d.A for d in designs)  # (n, n, N)
        self._B, self._C, self._M = (
            stack(d.B[:, 0] for d in designs),
            stack(d.C[0] for d in designs),
            stack(d.M for d in designs),
        )
        self._Kx, self._Nx = stack(d.K_x for d in designs), stack(d.N_x for d in designs)
        self._Kq, self._Nu = column(d.K_q for d in designs), column(d.N_u for d in designs)
        self.x_pred = stack(c.x_pred for c in members).astype(float)  # (n, N)
        self.integral = column(c.integral for c in members)
        rails = [c.rail for c in members]
        if len({rail is None for rail in rails}) != 1:
            raise ValueError("BatchLQR: some members have the voltage rail's anti-windup, some not")
        self._rails = [rail for rail in rails if rail is not None]
        if self._rails:  # LQR.step's anti-windup on the voltage rail
            self._CV, self._G = stack(r.C_V for r in self._rails), stack(r.G for r in self._rails)
            self._DV = column(r.D_V for r in self._rails)
            self._low_V, self._high_V = (column(r.limits_V[i] for r in self._rails) for i in (0, 1))
            self._post = column(c.post_gap_m for c in members)
            self._clips = np.array([r.filter_clips for r in self._rails])
            self._band = column(r.clip_band_m for r in self._rails)
        self._check_sums(members)

    def _check_sums(self, members: Sequence[LQR], draws: int = 16) -> None:
        """Each member's products as the scalar law's BLAS computes them, on ``draws`` random
        vectors: one may agree by chance (for the order-6 chain of a 2 ms delay, one vector in
        five did, and the one vector checked before had sent that LQR to a batch whose sums
        differ from the scalar law's in the last bit)."""
        rng = np.random.default_rng(0)
        for _ in range(draws):
            x = rng.normal(size=(self._A.shape[0], len(members)))
            gemv, dot_c, dot_k = _gemv(self._A, x), _dot(self._C, x), _dot(self._Kx, x)
            dot_v = _dot(self._CV, x) if self._rails else None
            for m, c in enumerate(members):
                own = x[:, m].copy()  # contiguous, as the scalar law's vectors are (a strided one takes another kernel)
                d = c.design
                same = np.array_equal(gemv[:, m], d.A @ own) and dot_c[m] == d.C[0] @ own and dot_k[m] == d.K_x @ own
                if dot_v is not None and c.rail is not None:
                    same = same and dot_v[m] == c.rail.C_V @ own
                if not same:
                    raise ValueError("BatchLQR: this BLAS sums matrix products in another order")

    def step(self, t_s: float, ref_m: np.ndarray, gap_meas_m: np.ndarray) -> np.ndarray:
        r = ref_m - self._gap
        y = gap_meas_m - self._gap
        x = self.x_pred + self._M * (y - _dot(self._C, self.x_pred))
        u = self._Nu * r - _dot(self._Kx, x - self._Nx * r) - self._Kq * self.integral
        applied = np.minimum(np.maximum(u, self._low), self._high)
        free = applied == u
        if self._rails:
            voltage = _dot(self._CV, x) + self._DV * applied
            off_rail = np.minimum(np.maximum(voltage, self._low_V), self._high_V) - voltage  # 0 within the rail
            off_rail = np.where(gap_meas_m < self._post, off_rail, 0.0)  # on the post the model does not hold
            free &= off_rail == 0.0
        self.integral = np.where(free, self.integral + self._dt * (r - y), self.integral)
        self.x_pred = _gemv(self._A, x) + self._B * applied
        if self._rails:
            clips = (off_rail != 0.0) & self._clips & (np.abs(y) < self._band)
            self.x_pred = np.where(clips, self.x_pred + self._G * off_rail, self.x_pred)
        return self._current + u


def _dot(row: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Σⱼ rowⱼ·xⱼ per member (both (n, N)), added left to right."""
    total = row[0] * x[0]
    for j in range(1, row.shape[0]):
        total = total + row[j] * x[j]
    return total


def _gemv(matrix: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A·x per member (A (n, n, N), x (n, N)): each row's even-indexed terms plus its odd ones."""
    products = matrix * x[None, :, :]  # (n, n, N)
    even = products[:, 0]
    for j in range(2, products.shape[1], 2):
        even = even + products[:, j]
    if products.shape[1] == 1:
        return even
    odd = products[:, 1]
    for j in range(3, products.shape[1], 2):
        odd = odd + products[:, j]
    return even + odd
