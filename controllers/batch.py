"""The controllers over N members at once: the same laws, one NumPy operation per term.

Each built-in controller (``EIMC``, ``PIV``, ``ConventionalIMC``, ``LQR``) and the PI
``CurrentLoop`` is an LTI law with saturations; its batch stacks N designed controllers (each
member may have its own gains, orders permitting) and steps them with the scalar law's
arithmetic in the scalar law's order, element-wise, so each member's command is the scalar
controller's bit for bit (the LQR's matrix products excepted: those are summed in a fixed
order, to within round-off of ``numpy``'s).  The blocks:

    DiscreteTF        y = b₀·u + z₁,  zᵢ ← bᵢ·u − aᵢ·y + zᵢ₊₁     (direct form II transposed)
    DelayLine         y[k] = u[k − nᵢ]                             (each member its own nᵢ)
    ClampedIntegrator y = s,  s ← clip(s + K·T·u, low, high)
    saturate          clip(x, low, high), NaN stays NaN

``batch_controller(controllers)`` returns the batch for a list of scalar controllers: the
vectorised one when all are one built-in type, otherwise :class:`PerMember`, which runs one
object per member behind the same interface (a user's controller: slower, but correct).
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Sequence

import numpy as np

from maglev.controllers.blocks import ClampedIntegrator, DelayLine, DiscreteTF
from maglev.controllers.current import CurrentLoop
from maglev.controllers.eimc import EIMC
from maglev.controllers.imc import ConventionalIMC
from maglev.controllers.lqr import LQR
from maglev.controllers.piv import PIV
from maglev.controllers.watchdog import ControllerTimeout, StepWatchdog, overrun_message


def saturate(x: np.ndarray, low, high) -> np.ndarray:
    """``blocks.saturate`` over arrays: min(max(x, low), high) (NaN stays NaN)."""
    return np.minimum(np.maximum(x, low), high)


def _column(values) -> np.ndarray:
    return np.array(list(values), dtype=float)


class BatchTF:
    """N ``DiscreteTF`` of one order, stepped together, from the filters' present states."""

    def __init__(self, filters: Sequence[DiscreteTF]):
        orders = {f.order for f in filters}
        if len(orders) != 1:
            raise ValueError(f"BatchTF: the filters' orders differ: {sorted(orders)}")
        self.order = n = orders.pop()
        self.b = list(np.array([f._b for f in filters], dtype=float).T.copy())  # bⱼ, one array of N each
        self.a = list(np.array([f._a for f in filters], dtype=float).T.copy())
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
            # the scalar buffer from its head holds u[k − n] … u[k − 1]
            for j in range(1, line.n + 1):
                self.ring[(self.head - j) % self.size, col] = line.buffer[(line._head - j) % line.n]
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
        self.gain = _column(i.gain for i in integrators)
        self.dt = _column(i.dt for i in integrators)
        self.low = _column(i.low for i in integrators)
        self.high = _column(i.high for i in integrators)
        self.state = _column(i.state for i in integrators)

    def step(self, u: np.ndarray) -> np.ndarray:
        y = self.state
        self.state = saturate(y + self.gain * self.dt * u, self.low, self.high)
        return y


class BatchCurrentLoop:
    """N ``CurrentLoop`` (PI, command limit, clamped integrator, ±V rail), from their present state."""

    def __init__(self, loops: Sequence[CurrentLoop]):
        self.dt = loops[0].dt
        self._kp = _column(loop._kp for loop in loops)
        self._low = _column(loop.current_limits_A[0] for loop in loops)
        self._high = _column(loop.current_limits_A[1] for loop in loops)
        self._limit = _column(loop.voltage_limit_V for loop in loops)
        self.integrator = BatchIntegrator([loop.integrator for loop in loops])

    def load(self, which, loops: Sequence[CurrentLoop]) -> None:
        """Members ``which`` take over the integrator states of ``loops`` (same gains) as they stand."""
        for i, loop in zip(which, loops):
            self.integrator.state[i] = loop.integrator.state

    def step(self, current_cmd_A: np.ndarray, current_meas_A: np.ndarray) -> np.ndarray:
        error = saturate(current_cmd_A, self._low, self._high) - current_meas_A
        limit = self._limit
        return saturate(self._kp * error + self.integrator.step(error), -limit, limit)


class BatchEIMC:
    """N ``EIMC`` (Fig. 3), stepped in ``EIMC.step``'s arithmetic.  The filters that can step
    together do, as one batch of 3N (K1, K0, K2: first order, inputs known once e is) and one
    of 2N (G*, K3: second order, inputs known once u_m is); the filters are independent, so
    the order they update in changes nothing."""

    def __init__(self, members: Sequence[EIMC]):
        self.dt = members[0].dt
        self.n = n = len(members)
        self._gap = _column(c.operating_gap_m for c in members)
        self._current = _column(c.operating_current_A for c in members)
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


class BatchPIV:
    """N ``PIV``, stepped in ``PIV.step``'s order."""

    def __init__(self, members: Sequence[PIV]):
        self.dt = members[0].dt
        self.velocity = BatchTF([c.velocity for c in members])
        self.integrator = BatchIntegrator([c.integrator for c in members])
        self._kp, self._kv, self._kff = (_column(getattr(c, k) for c in members) for k in ("_kp", "_kv", "_kff"))

    def step(self, t_s: float, ref_m: np.ndarray, gap_meas_m: np.ndarray) -> np.ndarray:
        error = ref_m - gap_meas_m
        velocity = self.velocity.step(gap_meas_m)
        return self._kff * ref_m + self._kp * error + self.integrator.step(error) - self._kv * velocity


class BatchIMC:
    """N ``ConventionalIMC`` (Fig. 1), stepped in its order."""

    def __init__(self, members: Sequence[ConventionalIMC]):
        self.dt = members[0].dt
        self._gap = _column(c.operating_gap_m for c in members)
        self._current = _column(c.operating_current_A for c in members)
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


class BatchLQR:
    """N ``LQR`` (one chain order).  Its matrix products are sums in the order the scalar
    law's BLAS calls add them (a dot product left to right; a matrix-vector product as the
    even-indexed terms plus the odd ones), checked at construction on each member's own
    matrices: a library that sums otherwise raises ValueError (``batch_controller`` then runs
    one object per member)."""

    def __init__(self, members: Sequence[LQR]):
        orders = {c._A.shape[0] for c in members}
        if len(orders) != 1:
            raise ValueError(f"BatchLQR: the members' chain orders differ: {sorted(orders)}")
        self.dt = members[0].dt
        self._dt = _column(c.dt for c in members)
        self._gap = _column(c.operating_gap_m for c in members)
        self._current = _column(c.operating_current_A for c in members)
        self._low = _column(c.current_limits_A[0] - c.operating_current_A for c in members)
        self._high = _column(c.current_limits_A[1] - c.operating_current_A for c in members)
        stack = np.stack
        self._A = stack([c._A for c in members], axis=-1)  # (n, n, N)
        self._B, self._C, self._M = (stack([getattr(c, k) for c in members], axis=-1) for k in ("_B", "_C", "_M"))
        self._Kx, self._Nx = (stack([getattr(c, k) for c in members], axis=-1) for k in ("_Kx", "_Nx"))
        self._Kq, self._Nu = _column(c._Kq for c in members), _column(c._Nu for c in members)
        self.x_pred = stack([c.x_pred for c in members], axis=-1).astype(float)  # (n, N)
        self.integral = _column(c.integral for c in members)
        self._rails = [c.rail for c in members]
        if len({rail is not None for rail in self._rails}) != 1:
            raise ValueError("BatchLQR: some members have the voltage rail's anti-windup, some not")
        rails = [rail for rail in self._rails if rail is not None]
        self._rail = bool(rails)
        if rails:  # LQR.step's anti-windup on the voltage rail (controllers.lqr.VoltageRail)
            self._CV, self._G = (stack([getattr(rail, k) for rail in rails], axis=-1) for k in ("C_V", "G"))
            self._DV = _column(rail.D_V for rail in rails)
            self._low_V, self._high_V = (_column(rail.limits_V[i] for rail in rails) for i in (0, 1))
            self._post = _column(c.post_gap_m for c in members)
            self._clips = np.array([rail.filter_clips for rail in rails])
        self._check_sums(members)

    def _check_sums(self, members: Sequence[LQR]) -> None:
        x = np.random.default_rng(0).normal(size=(self._A.shape[0], len(members)))
        gemv, dot_c, dot_k = _gemv(self._A, x), _dot(self._C, x), _dot(self._Kx, x)
        dot_v = _dot(self._CV, x) if self._rail else None
        for m, c in enumerate(members):
            own = x[:, m].copy()  # contiguous, as the scalar law's vectors are (a strided one takes another kernel)
            if not (np.array_equal(gemv[:, m], c._A @ own) and dot_c[m] == c._C @ own and dot_k[m] == c._Kx @ own):
                raise ValueError("BatchLQR: this BLAS sums matrix products in another order")
            rail = self._rails[m]
            if dot_v is not None and rail is not None and dot_v[m] != rail.C_V @ own:
                raise ValueError("BatchLQR: this BLAS sums matrix products in another order")

    def step(self, t_s: float, ref_m: np.ndarray, gap_meas_m: np.ndarray) -> np.ndarray:
        r = ref_m - self._gap
        y = gap_meas_m - self._gap
        x = self.x_pred + self._M * (y - _dot(self._C, self.x_pred))
        u = self._Nu * r - _dot(self._Kx, x - self._Nx * r) - self._Kq * self.integral
        applied = np.minimum(np.maximum(u, self._low), self._high)
        free = applied == u
        if self._rail:
            voltage = _dot(self._CV, x) + self._DV * applied
            off_rail = np.minimum(np.maximum(voltage, self._low_V), self._high_V) - voltage  # 0 inside the rail
            off_rail = np.where(gap_meas_m < self._post, off_rail, 0.0)  # on the post: no rail
            free &= off_rail == 0.0
        self.integral = np.where(free, self.integral + self._dt * (r - y), self.integral)
        self.x_pred = _gemv(self._A, x) + self._B * applied
        if self._rail:
            self.x_pred = np.where((off_rail != 0.0) & self._clips, self.x_pred + self._G * off_rail, self.x_pred)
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


class PerMember:
    """One scalar controller per member behind the batch interface (any controller).

    A member whose controller raises, returns a non-finite number or takes longer than
    ``time_limit_s`` gets NaN, and ``errors[i]`` is (the run's message, the error: type,
    message, traceback), as ``sim.loop.simulate`` reports them.  ``with batch.watchdog:``
    around the loop stops a member's step that never returns (``controllers.watchdog``, at
    the smallest of the limits)."""

    def __init__(self, members: Sequence, time_limit_s: float | Sequence[float] = math.inf):
        self.members = list(members)
        self.dt = self.members[0].dt
        limits = [time_limit_s] * len(self.members) if isinstance(time_limit_s, (int, float)) else time_limit_s
        self.time_limit_s = list(limits)
        self.errors: dict[int, tuple[str, dict[str, str]]] = {}
        self.watchdog = StepWatchdog(min(self.time_limit_s))

    def step(self, t_s: float, ref_m: np.ndarray, gap_meas_m: np.ndarray, active: np.ndarray | None = None):
        out = np.full(len(self.members), math.nan)
        refs, gaps = ref_m.tolist(), gap_meas_m.tolist()
        perf_counter, started = time.perf_counter, self.watchdog.started
        for i, controller in enumerate(self.members):
            if (active is not None and not active[i]) or i in self.errors:
                continue
            try:
                started[0] = asked = perf_counter()
                value = float(controller.step(t_s, refs[i], gaps[i]))
                took = perf_counter() - asked
                started[0] = math.inf
            except ControllerTimeout as overrun:
                message = overrun_message(self.watchdog.limit_s, overrun.args[0])
                self.errors[i] = (message, {"type": "ControllerTimeout", "message": message, "traceback": ""})
                continue
            except Exception as failure:  # the member's bug ends its run only
                started[0] = math.inf
                error = {"type": type(failure).__name__, "message": str(failure), "traceback": traceback.format_exc()}
                self.errors[i] = (f"the controller raised {type(failure).__name__}", error)
                continue
            message = ""
            if not math.isfinite(value):
                message = f"the controller returned {value}"
            elif took > self.time_limit_s[i]:
                message = f"one controller step took {took:.3g} s (limit {self.time_limit_s[i]:g} s)"
            if message:
                self.errors[i] = (message, {"type": "ControllerError", "message": message, "traceback": ""})
            else:
                out[i] = value
        return out


_BATCHES: dict[type, type] = {EIMC: BatchEIMC, PIV: BatchPIV, ConventionalIMC: BatchIMC, LQR: BatchLQR}


def batch_controller(controllers: Sequence, time_limit_s: float | Sequence[float] = math.inf):
    """The batch of ``controllers`` (each at the state it is in): vectorised when all are of
    one built-in type (exactly that type: a subclass may change the law), else ``PerMember``."""
    kinds = {type(c) for c in controllers}
    if len(kinds) == 1:
        kind = kinds.pop()
        batch = _BATCHES.get(kind)
        if batch is not None:
            try:
                return batch(controllers)
            except ValueError:  # orders that differ: one object per member still works
                pass
    return PerMember(controllers, time_limit_s)
