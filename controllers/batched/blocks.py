"""The blocks of ``controllers.blocks`` over N members: one NumPy operation per term, in the
scalar block's arithmetic and order, element-wise (so each member's output is its scalar
block's, bit for bit), built from the scalar blocks' public state:

    DiscreteTF        y = b₀·u + z₁,  zᵢ ← bᵢ·u − aᵢ·y + zᵢ₊₁     (direct form II transposed)
    DelayLine         y[k] = u[k − nᵢ]                             (each member its own nᵢ)
    ClampedIntegrator y = s,  s ← clip(s + K·T·u, low, high)
    saturate          clip(x, low, high), NaN stays NaN
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from maglev.controllers.blocks import ClampedIntegrator, DelayLine, DiscreteTF


def saturate(x: np.ndarray, low, high) -> np.ndarray:
    """``blocks.saturate`` over arrays: min(max(x, low), high) (NaN stays NaN)."""
    return np.minimum(np.maximum(x, low), high)


def column(values) -> np.ndarray:
    return np.array(list(values), dtype=float)


class BatchTF:
    """N ``DiscreteTF`` of one order, stepped together, from the filters' present states."""

    def __init__(self, filters: Sequence[DiscreteTF]):
        orders = {f.order for f in filters}
        if len(orders) != 1:
            raise ValueError(f"BatchTF: the filters' orders differ: {sorted(orders)}")
        self.order = n = orders.pop()
        self.b = list(np.array([f.num_z for f in filters], dtype=float).T.copy())  # bⱼ, one array of N each
        self.a = list(np.array([f.den_z for f in filters], dtype=float).T.copy())
        self.z = list(np.array([f.state for f in filters], dtype=float).reshape(len(filters), n).T.copy())

    def step(self, u: np.ndarray) -> np.ndarray:
        z, b, a, n = self.z, self.b, self.a, self.order
        if n == 0:
            return b[0] * u
        y = b[0] * u + z[0]
        for i in range(n - 1):
            z[i] = b[i + 1] * u - a[i + 1] * y + z[i + 1]
        z[n - 1] = b[n] * u - a[n] * y
        return y

    def peek(self) -> np.ndarray:
        """y[k] before u[k] (strictly proper filters): z₁."""
        return self.z[0] if self.order else np.zeros_like(self.b[0])


class BatchDelay:
    """N ``DelayLine``, member i delaying by nᵢ samples (a ring of max nᵢ + 1 samples), from
    the lines' present contents."""

    def __init__(self, lines: Sequence[DelayLine]):
        self.n = np.array([d.n for d in lines], dtype=int)
        self.size = int(self.n.max()) + 1
        self._members = np.arange(len(lines))
        self.ring = np.zeros((self.size, len(lines)))
        self.head = 0
        self.load(range(len(lines)), lines)

    def load(self, which, lines: Sequence[DelayLine]) -> None:
        """Members ``which`` take over ``lines`` (their delays and contents) as they stand."""
        for col, line in zip(which, lines):
            if line.n >= self.size:
                raise ValueError(f"BatchDelay: member {col}'s delay of {line.n} samples exceeds {self.size - 1}")
            self.n[col] = line.n
            for j, value in enumerate(reversed(line.contents()), start=1):  # u[k − 1], u[k − 2], …
                self.ring[(self.head - j) % self.size, col] = value
        self._uniform = int(self.n[0]) if (self.n == self.n[0]).all() else None

    @classmethod
    def of_size(cls, members: int, longest: int) -> BatchDelay:
        """Delay lines for ``members`` members, none yet delaying, room for ``longest`` samples."""
        batch = cls([DelayLine(0)] * members)
        batch.size = longest + 1
        batch.ring = np.zeros((batch.size, members))
        return batch

    def step(self, u: np.ndarray) -> np.ndarray:
        if self.size == 1:
            return u
        ring, head = self.ring, self.head
        ring[head] = u
        if self._uniform is not None:
            y = ring[(head - self._uniform) % self.size].copy()
        else:
            y = ring[(head - self.n) % self.size, self._members]
        self.head = (head + 1) % self.size
        return y


class BatchIntegrator:
    """N ``ClampedIntegrator``."""

    def __init__(self, integrators: Sequence[ClampedIntegrator]):
        self.gain = column(i.gain for i in integrators)
        self.dt = column(i.dt for i in integrators)
        self.low = column(i.low for i in integrators)
        self.high = column(i.high for i in integrators)
        self.state = column(i.state for i in integrators)

    def step(self, u: np.ndarray) -> np.ndarray:
        y = self.state
        self.state = saturate(y + self.gain * self.dt * u, self.low, self.high)
        return y
