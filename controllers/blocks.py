"""Discrete-time building blocks.  Each one has fixed settings, explicit state and ``reset()``.

All share one time base: the sample period ``dt`` [s].  Each block's ``step(u)`` takes the
input at sample k and returns the output at sample k.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike


def saturate(x: float, low: float, high: float) -> float:
    """y[k] = min(max(x[k], low), high); NaN stays NaN, so a fault is never hidden."""
    return low if x < low else high if x > high else x


@functools.lru_cache(maxsize=256)
def _discretise(num_bytes: bytes, den_bytes: bytes, dt: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) in z, len(b) = len(a), of num(s)/den(s) (float64 coefficients as bytes, the
    cache's key; ``cont2discrete``): one design of a sweep's controllers serves all its
    points, so it is made once."""
    num, den = np.frombuffer(num_bytes), np.frombuffer(den_bytes)
    if den.size == 1:  # a static gain: nothing to discretise
        b, a = num / den, np.ones(1)
    else:
        import scipy.signal  # imported when a filter is made, not with the module

        b, a, _ = scipy.signal.cont2discrete((num, den), dt, method=method)
        b = np.atleast_1d(np.squeeze(b))
        # ZOH leaves round-off (~1e-20) where a strictly proper filter has an exact zero
        b[np.abs(b) < 1e-13 * np.max(np.abs(b))] = 0.0
    b = np.concatenate([np.zeros(a.size - b.size), b])
    b.flags.writeable = a.flags.writeable = False
    return b, a


class DiscreteTF:
    """A SISO transfer function b(z)/a(z), discretised from a continuous one.

    Difference equation (direct form II transposed, a₀ = 1, n = order):

        y[k]   = b₀·u[k] + z₁[k]
        zᵢ[k+1] = bᵢ·u[k] − aᵢ·y[k] + zᵢ₊₁[k],   z_{n+1} ≡ 0

    Initial output: after ``reset()`` the state is zero, so y[0] = b₀·u[0].  After
    ``reset(u0)`` the filter is at rest with a constant input u0, so y[0] = (b(1)/a(1))·u0 if
    u[0] = u0 (a bumpless start; needs a(1) ≠ 0, i.e. no pole at z = 1).

    Parameters
    ----------
    num, den : continuous-time coefficients in s, highest power first (proper: len(num) ≤ len(den)).
    dt : sample period [s].
    method : any ``scipy.signal.cont2discrete`` method ("zoh", "tustin", "bilinear", "foh", ...).
    """

    def __init__(self, num: ArrayLike, den: ArrayLike, dt: float, method: str = "tustin"):
        num = np.atleast_1d(np.asarray(num, dtype=float))
        den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r}: must be a number > 0 s")
        if den.size == 0 or not np.all(np.isfinite(den)) or not np.all(np.isfinite(num)):
            raise ValueError(
                f"transfer function {num.tolist()}/{den.tolist()}: coefficients must be finite, den nonzero"
            )
        num = np.trim_zeros(num, "f") if np.any(num) else np.zeros(1)
        if num.size > den.size:
            raise ValueError(
                f"transfer function {num.tolist()}/{den.tolist()} is improper: len(num) must be ≤ len(den)"
            )
        self.continuous = (num, den)
        self.dt = dt
        self.method = method
        b, a = _discretise(num.tobytes(), den.tobytes(), dt, method)  # bytes: −0.0 and 0.0 are two keys
        self.num_z = b / a[0]  # coefficients in z⁻¹: b₀ + b₁z⁻¹ + …
        self.den_z = a / a[0]
        self._b = self.num_z.tolist()
        self._a = self.den_z.tolist()
        self._n = len(self._a) - 1
        self._coeffs = tuple(self._b + self._a[1:])
        self._strictly_proper = self._b[0] == 0.0
        self.reset()

    def coefficients(self) -> dict[str, list[float]]:
        """b(z⁻¹) and a(z⁻¹), JSON-ready."""
        return {"num_z": self.num_z.tolist(), "den_z": self.den_z.tolist()}

    @property
    def order(self) -> int:
        return self._n

    def reset(self, initial_input: float = 0.0) -> None:
        self.state = [0.0] * self._n
        if initial_input != 0.0 and self._n:
            y = self.dc_gain() * initial_input
            # at rest: zᵢ = Σ_{j ≥ i} (b_j·u0 − a_j·y0)
            acc = 0.0
            for i in range(self._n, 0, -1):
                acc += self._b[i] * initial_input - self._a[i] * y
                self.state[i - 1] = acc

    def step(self, u: float) -> float:
        z, n = self.state, self._n
        # orders 1 and 2 (every block of the controllers) are unrolled: this runs every tick
        if n == 1:
            b0, b1, a1 = self._coeffs
            y = b0 * u + z[0]
            z[0] = b1 * u - a1 * y
            return y
        if n == 2:
            b0, b1, b2, a1, a2 = self._coeffs
            y = b0 * u + z[0]
            z[0] = b1 * u - a1 * y + z[1]
            z[1] = b2 * u - a2 * y
            return y
        b, a = self._b, self._a
        y = b[0] * u + (z[0] if n else 0.0)
        for i in range(n - 1):
            z[i] = b[i + 1] * u - a[i + 1] * y + z[i + 1]
        if n:
            z[n - 1] = b[n] * u - a[n] * y
        return y

    def peek(self) -> float:
        """y[k] before u[k] is known, for a strictly proper filter (y[k] = z₁[k])."""
        if not self._strictly_proper:
            raise ValueError("peek() needs a strictly proper filter (b₀ = 0), e.g. discretised by ZOH")
        return self.state[0] if self._n else 0.0

    def dc_gain(self) -> float:
        """b(1)/a(1), the steady-state gain of the discrete filter."""
        den = float(np.sum(self.den_z))
        if den == 0.0:
            raise ValueError("the filter has a pole at z = 1: no steady state")
        return float(np.sum(self.num_z)) / den


def filtered_derivative(
    gain: float, tau_s: float, tau_filter_s: float, dt: float, method: str = "tustin"
) -> DiscreteTF:
    """A PD law with a first-order derivative filter, K·(τ·s + 1)/(τ_f·s + 1), discretised.

    Difference equation: that of :class:`DiscreteTF` (order 1).  Initial output: K·(b₀/1)·u[0].
    τ_f > 0 makes the law proper and caps its high-frequency gain at K·τ/τ_f.
    """
    if not (tau_filter_s > 0):
        raise ValueError(f"tau_filter_s = {tau_filter_s!r}: the derivative filter needs τ_f > 0 s")
    return DiscreteTF([gain * tau_s, gain], [tau_filter_s, 1.0], dt, method)


class DelayLine:
    """y[k] = u[k − n] for n whole samples.

    Initial output: ``initial`` (default 0) for the first n samples, then the input from n
    samples earlier.  n = 0 passes the input through.
    """

    def __init__(self, n: int, initial: float = 0.0):
        if not (isinstance(n, (int, np.integer)) and n >= 0):
            raise ValueError(f"delay n = {n!r}: must be a whole number of samples ≥ 0")
        self.n = int(n)
        self.initial = initial
        self.reset()

    def reset(self) -> None:
        self.buffer = [self.initial] * self.n
        self._head = 0

    def contents(self) -> list[float]:
        """What the line holds, oldest first: u[k − n], …, u[k − 1]."""
        return self.buffer[self._head :] + self.buffer[: self._head]

    def step(self, u: float) -> float:
        if self.n == 0:
            return u
        y = self.buffer[self._head]
        self.buffer[self._head] = u
        self._head = (self._head + 1) % self.n
        return y


class ClampedIntegrator:
    """An integrator with anti-windup by clamping (forward Euler).

    Difference equation:

        y[k]   = s[k]
        s[k+1] = min(max(s[k] + K·dt·u[k], low), high)

    Initial output: ``initial`` (default 0), clamped to [low, high].
    """

    def __init__(self, gain: float, dt: float, low: float, high: float, initial: float = 0.0):
        if not (low <= high):
            raise ValueError(f"integrator limits [{low}, {high}]: low must be ≤ high")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r}: must be a number > 0 s")
        self.gain, self.dt, self.low, self.high = gain, dt, low, high
        self.initial = saturate(initial, low, high)
        self.reset()

    def reset(self) -> None:
        self.state = self.initial

    def step(self, u: float) -> float:
        y = self.state
        self.state = saturate(y + self.gain * self.dt * u, self.low, self.high)
        return y
