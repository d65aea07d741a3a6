"""Constrained linear MPC on the named chain: the current box and the voltage rail (beyond the paper).

Model: the chain a position controller drives (``sim.linear.plant_chain``: command delay, PI
current loop, amplifier, ZOH-sampled twin), linearised at (x_b0, I_c0, V_0 = (R_c + R_s)·I_c0),
at the control period T, with a disturbance d for offset-free tracking: a force on the ball
the model lacks, in amperes of coil current (E: how a current the force law sees, but the coil
does not carry, moves the state; a mass or K_m mismatch, an offset of the sensor):

    x[k+1] = A·x[k] + B·u[k] + E·d[k],   d[k+1] = d[k]
    gap y = C_y·x,   current I = C_I·x,   voltage V = C_V·x + D_V·u     (deviations)

The controller measures the coil current (``controllers.base.MeasuringController``).  A
steady-state Kalman filter (``dlqe``) on z = (x, d) from m = (y, I), in its current-estimate form,
predicts with the voltage the amplifier can give, the rail's clip (``G``: how V enters x); on the
post, where the model does not hold, the estimate is the model's rest at the reading, and d̂
falls at ``LIFT_RATE_A_S`` while the current would lift the model's ball but the ball stays down:

    ẑ[k|k]   = ẑ[k|k−1] + M·(m[k] − H·ẑ[k|k−1])
    ẑ[k+1|k] = F·ẑ[k|k] + B_z·sat(u[k]) + G·(clip(V̂, V_min, V_max) − V̂),   V̂ = C_V·x̂ + D_V·sat(u)

Target, the steady state with y = r under d̂:  [A − I, B; C_y, 0]·[x_s; u_s] = [−E·d̂; r].

The QP, over N blocks of m samples (the command held over a block), every sample's voltage
inside the rail (a slack ε ≥ 0 keeps it feasible), Q and R by Bryson's rule, P the block
model's DARE solution (unconstrained, it is the LQR of the block model):

    min  Σ_{i=1}^{N−1} ‖x_i − x_s‖²_Q + ‖x_N − x_s‖²_P + Σ_{i=0}^{N−1} R·(u_i − u_s)² + ρ·ε²
    s.t. x_{i+1} = Φ·x_i + Γ_m·u_i + Λ_m·d̂,   x_0 = x̂[k|k]
         I_min − I_c0 ≤ u_i ≤ I_max − I_c0
         V_min − V_0 − ε ≤ C_V·(A^j·x_i + Γ_j·u_i + Λ_j·d̂) + D_V·u_i ≤ V_max − V_0 + ε,  j = 0 … m − 1

with Φ = A^m, Γ_j = Σ_{l<j} A^l·B and Λ_j = Σ_{l<j} A^l·E.  I_cmd = I_c0 + u_0*.  OSQP solves it, sparse (states
kept as variables), warm-started from the last solution; the states are scaled to O(1) first
(``state_scales``).  Without constraints active the law is linear: ``linear_system()`` is that
law (the KKT solution of the equality-constrained QP), its inputs r, y and the current.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A


@dataclass(frozen=True)
class MPCDesign:
    """Everything the MPC steps with (SI, states in the scaled coordinates x̃ = x/scale)."""

    dt: float
    A: np.ndarray  # (n, n)
    B: np.ndarray  # (n,)
    C_y: np.ndarray
    C_I: np.ndarray
    C_V: np.ndarray
    D_V: float
    G: np.ndarray  # how the voltage enters the state: x⁺ = A·x + B·u + G·(V_applied − V)
    E: np.ndarray  # how the disturbance enters it: x⁺ = … + E·d
    M: np.ndarray  # (n + 1, 2) the Kalman gain on (y, I)
    target: np.ndarray  # (n + 1, 2): (x_s, u_s) = target @ (r, d̂)
    horizon: int
    block: int
    P: np.ndarray  # the QP's quadratic cost (sparse CSC)
    A_qp: np.ndarray  # the QP's constraint matrix (sparse CSC)
    cost_rows: np.ndarray  # (variables, n + 1): q = cost_rows @ (x_s, u_s)
    bound_x0: np.ndarray  # (rows, n): how x_0 moves the bounds
    bound_d: np.ndarray  # (rows,): how d̂ moves them
    lower: np.ndarray  # the bounds at x_0 = 0, d̂ = 0
    upper: np.ndarray
    linear_law: np.ndarray  # (n + 2,): u_0 = linear_law @ (x_0, d̂, r) without the constraints
    voltage_limits: tuple[float, float]  # deviations [V]
    command_limits: tuple[float, float]  # deviations [A]


def _block_matrices(A: np.ndarray, B: np.ndarray, m: int) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """(Φ = A^m, [A^j], [Σ_{l<j} A^l·B]) for j = 0 … m."""
    powers, gammas = [np.eye(A.shape[0])], [np.zeros_like(B)]
    for _ in range(m):
        gammas.append(gammas[-1] + powers[-1] @ B)
        powers.append(A @ powers[-1])
    return powers[m], powers, gammas


def design_mpc(
    A,
    B,
    C,
    D,
    dt: float,
    voltage_input,
    disturbance_input,
    state_scales,
    operating_current_A: float,
    operating_voltage_V: float,
    voltage_limits_V: tuple[float, float],
    gap_error_m: float,
    current_A: float,
    horizon: int,
    block: int,
    process_noise_A: float,
    disturbance_noise_A: float,
    measurement_noise_m: float,
    current_noise_A: float,
    current_limits_A: tuple[float, float] = CURRENT_COMMAND_LIMITS_A,
    slack_weight: float = 1e4,
    state_weight: float = 1e-6,
) -> MPCDesign:
    """The MPC of the module docstring on the chain (A, B, C, D), whose outputs are, in this
    order, the gap [m], the coil current [A] and the amplifier's voltage [V] (deviations);
    ``voltage_input`` is G, how the amplifier's voltage enters the state (the plant's ZOH input),
    ``disturbance_input`` E, how d does, ``state_scales`` each state's typical size (in its unit), for the solver."""
    import control
    import scipy.linalg
    import scipy.sparse as sp

    for name, value in (
        ("dt", dt),
        ("gap_error_m", gap_error_m),
        ("current_A", current_A),
        ("process_noise_A", process_noise_A),
        ("disturbance_noise_A", disturbance_noise_A),
        ("measurement_noise_m", measurement_noise_m),
        ("current_noise_A", current_noise_A),
    ):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"MPC {name} = {value!r}: must be > 0")
    if not (isinstance(horizon, int) and horizon >= 1 and isinstance(block, int) and block >= 1):
        raise ValueError(f"MPC horizon = {horizon!r} blocks of {block!r} samples: both must be whole numbers ≥ 1")
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, D))
    n = A.shape[0]
    if B.shape != (n, 1) or C.shape != (3, n) or D.shape != (3, 1) or D[0, 0] or D[1, 0]:
        raise ValueError(
            f"MPC: the chain must map u to (gap, current, voltage), the first two strictly proper; "
            f"A {A.shape}, B {B.shape}, C {C.shape}, D {D.shape}"
        )
    scale = np.asarray(state_scales, dtype=float)
    if scale.shape != (n,) or not np.all(scale > 0) or {np.shape(voltage_input), np.shape(disturbance_input)} != {(n,)}:
        raise ValueError(f"MPC state_scales, voltage_input, disturbance_input: {n} numbers each (scales > 0)")
    # scaled coordinates x̃ = x/scale: every state O(1), for the solver's tolerances
    A, B, C = A * scale[None, :] / scale[:, None], B[:, 0] / scale, C * scale[None, :]
    C_y, C_I, C_V, D_V = C[0], C[1], C[2], float(D[2, 0])
    G = np.asarray(voltage_input, dtype=float) / scale
    E = np.asarray(disturbance_input, dtype=float) / scale

    # ---- estimator on z = (x, d): m = (y, I) -------------------------------------------------
    F = np.block([[A, E[:, None]], [np.zeros((1, n)), np.ones((1, 1))]])
    H = np.vstack([np.append(C_y, 0.0), np.append(C_I, 0.0)])
    W = np.diag([process_noise_A**2, disturbance_noise_A**2])
    Gw = np.block([[B[:, None], np.zeros((n, 1))], [np.zeros((1, 1)), np.ones((1, 1))]])
    V_noise = np.diag([measurement_noise_m**2, current_noise_A**2])
    _, Pz, _ = control.dlqe(F, Gw, H, W, V_noise)
    M = Pz @ H.T @ np.linalg.inv(H @ Pz @ H.T + V_noise)

    # ---- target: (x_s, u_s) = target @ (r, d) -------------------------------------------------
    kkt = np.block([[A - np.eye(n), B[:, None]], [C_y[None, :], np.zeros((1, 1))]])
    rhs = np.zeros((n + 1, 2))
    rhs[:n, 1] = -E  # d
    rhs[n, 0] = 1.0  # r
    target = np.linalg.solve(kkt, rhs)

    # ---- the QP -------------------------------------------------------------------------------
    N, m = horizon, block
    Phi, powers, gammas = _block_matrices(A, B, m)
    _, _, lambdas = _block_matrices(A, E, m)
    Gm = gammas[m]
    Q = np.outer(C_y, C_y) / gap_error_m**2 + state_weight * np.eye(n)
    R = 1.0 / current_A**2
    Pn = scipy.linalg.solve_discrete_are(Phi, Gm[:, None], Q, np.array([[R]]))
    nx, nu = N * n, N  # variables: x_1 … x_N, u_0 … u_{N−1}, ε
    size = nx + nu + 1
    cost = sp.block_diag([sp.kron(sp.eye(N - 1), Q), Pn, R * sp.eye(N), [[slack_weight]]], format="csc")
    # q = −cost·(x_s …, u_s …, 0): the linear term from the target
    cost_rows = np.zeros((size, n + 1))
    for i in range(N):
        weight = Pn if i == N - 1 else Q
        cost_rows[i * n : (i + 1) * n, :n] = -weight
        cost_rows[nx + i, n] = -R
    # equalities: x_{i+1} − Φ·x_i − Γ_m·u_i = Λ_m·d (+ Φ·x_0 for i = 0)
    eq = sp.lil_matrix((nx, size))
    for i in range(N):
        eq[i * n : (i + 1) * n, i * n : (i + 1) * n] = np.eye(n)
        if i:
            eq[i * n : (i + 1) * n, (i - 1) * n : i * n] = -Phi
        eq[i * n : (i + 1) * n, nx + i] = -Gm[:, None]
    eq_x0 = np.zeros((nx, n))
    eq_x0[:n] = Phi
    eq_d = np.tile(lambdas[m], N)
    # the current box on each u_i
    box = sp.hstack([sp.csc_matrix((N, nx)), sp.eye(N), sp.csc_matrix((N, 1))])
    # the voltage at every sample j of every block i, the slack widening both sides
    rows = N * m
    volt = sp.lil_matrix((2 * rows, size))
    volt_x0 = np.zeros((2 * rows, n))
    volt_d = np.zeros(2 * rows)
    for i in range(N):
        for j in range(m):
            row = i * m + j
            cx = C_V @ powers[j]  # on x_i
            cu = C_V @ gammas[j] + D_V  # on u_i
            for side, sign in ((0, 1.0), (rows, -1.0)):  # V + ε ≥ V_min, V − ε ≤ V_max
                if i:
                    volt[side + row, (i - 1) * n : i * n] = cx[None, :]
                volt[side + row, nx + i] = cu
                volt[side + row, size - 1] = sign
            if not i:
                volt_x0[row] = volt_x0[rows + row] = -cx
            volt_d[row] = volt_d[rows + row] = -C_V @ lambdas[j]
    slack = sp.hstack([sp.csc_matrix((1, nx + nu)), sp.eye(1)])
    A_qp = sp.vstack([eq, box, volt, slack], format="csc")
    low_u, high_u = (limit - operating_current_A for limit in current_limits_A)
    low_v, high_v = (limit - operating_voltage_V for limit in voltage_limits_V)
    inf = np.inf
    lower = np.concatenate([np.zeros(nx), np.full(N, low_u), np.full(rows, low_v), np.full(rows, -inf), [0.0]])
    upper = np.concatenate([np.zeros(nx), np.full(N, high_u), np.full(rows, inf), np.full(rows, high_v), [inf]])
    bound_x0 = np.vstack([eq_x0, np.zeros((N, n)), volt_x0, np.zeros((1, n))])
    bound_d = np.concatenate([eq_d, np.zeros(N), volt_d, [0.0]])

    # ---- the unconstrained law: u_0 = linear_law @ (x_0, d, r), from the KKT system ----------
    kkt_qp = sp.bmat([[cost, eq.T], [eq, None]], format="csc").toarray()
    params = np.zeros((size + nx, n + 2))
    xs_us = np.hstack([np.zeros((n + 1, n)), target[:, 1:2], target[:, 0:1]])  # (x_s, u_s) per (x_0, d, r)
    params[:size] = -(cost_rows @ xs_us)
    params[size:, :n] = eq_x0
    params[size:, n] = eq_d
    solution = np.linalg.solve(kkt_qp, params)
    linear_law = solution[nx]  # u_0

    return MPCDesign(
        dt=dt,
        A=A,
        B=B,
        C_y=C_y,
        C_I=C_I,
        C_V=C_V,
        D_V=D_V,
        G=G,
        E=E,
        M=M,
        target=target,
        horizon=N,
        block=m,
        P=cost,
        A_qp=A_qp,
        cost_rows=cost_rows,
        bound_x0=bound_x0,
        bound_d=bound_d,
        lower=lower,
        upper=upper,
        linear_law=linear_law,
        voltage_limits=(low_v, high_v),
        command_limits=(low_u, high_u),
    )


#: OSQP's iterations a step may take (a few µs each: a step stays well inside a 1 ms period); an
#: iterate stopped there is used (ADMM's iterates approach the optimum; the next step starts from it)
MAX_ITERATIONS = 60
#: on the post, with the current the model says lifts the ball, d̂ falls at this rate [A/s]: a ball
#: heavier than the model's (or a weaker magnet) is lifted by the disturbance estimate, as an
#: integral would lift it; 0.1 A more takes 0.1 s
LIFT_RATE_A_S = 1.0
#: OSQP's statuses whose iterate is used: solved, solved inaccurate, the iteration limit reached
_USABLE = (1, 2, 7)


class MPC:
    """The constrained MPC position controller (module docstring); it measures the coil current."""

    label = "MPC"
    measures_current = True

    def __init__(
        self,
        design: MPCDesign,
        operating_gap_m: float,
        operating_current_A: float,
        operating_voltage_V: float,
        post_gap_m: float = math.inf,
    ):
        import osqp

        self.design = design
        self.dt = design.dt
        self.operating_gap_m = operating_gap_m
        self.operating_current_A = operating_current_A
        self.operating_voltage_V = operating_voltage_V
        self.post_gap_m = post_gap_m
        d = design

        n = d.A.shape[0]
        self._n = n
        self._F = np.block([[d.A, d.E[:, None]], [np.zeros((1, n)), np.ones((1, 1))]])
        self._Bz = np.append(d.B, 0.0)
        self._Gz = np.append(d.G, 0.0)
        self._H = np.vstack([np.append(d.C_y, 0.0), np.append(d.C_I, 0.0)])
        self._solver = osqp.OSQP()
        self._solver.setup(
            d.P,
            np.zeros(d.P.shape[0]),
            d.A_qp,
            d.lower,
            d.upper,
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=1e-5,
            eps_rel=1e-5,
            max_iter=MAX_ITERATIONS,
            check_termination=5,
        )
        self._u_index = n * d.horizon
        self.reset()

    def reset(self, initial_gap_m: float | None = None) -> None:
        """At rest at ``initial_gap_m`` (the model's steady state there, no disturbance): the first
        command is the model's equilibrium current there (a bumpless start)."""
        y0 = 0.0 if initial_gap_m is None else initial_gap_m - self.operating_gap_m
        xs = self.design.target[: self._n, 0] * y0
        self.z_pred = np.append(xs, 0.0)
        self.solves, self.unsolved = 0, 0

    def step(self, t_s: float, ref_m: float, gap_meas_m: float, current_meas_A: float, voltage_V=None) -> float:
        d = self.design
        r = ref_m - self.operating_gap_m
        reading = np.array([gap_meas_m - self.operating_gap_m, current_meas_A - self.operating_current_A])
        if gap_meas_m >= self.post_gap_m:  # on the post the model does not hold: at rest there
            dist = float(self.z_pred[self._n])
            rest = d.target[: self._n] @ np.array([reading[0], 0.0])  # the model's rest there, no disturbance
            if reading[1] + dist >= d.C_I @ rest:  # enough current to lift the model's ball, and still down:
                dist -= LIFT_RATE_A_S * self.dt  # the force the model lacks is larger
            z = np.append(d.target[: self._n] @ np.array([reading[0], dist]), dist)
        else:
            z = self.z_pred + d.M @ (reading - self._H @ self.z_pred)
        x, dist = z[: self._n], float(z[self._n])
        target = d.target @ np.array([r, dist])
        shift = d.bound_x0 @ x + d.bound_d * dist
        self._solver.update(q=d.cost_rows @ target, l=d.lower + shift, u=d.upper + shift)
        result = self._solver.solve(raise_error=False)
        self.solves += 1
        u = float(result.x[self._u_index]) if result.info.status_val in _USABLE else math.nan
        low, high = d.command_limits
        if not math.isfinite(u):  # no usable iterate: the unconstrained law, clamped
            self.unsolved += 1
            u = float(d.linear_law @ np.concatenate([x, [dist, r]]))
        applied = min(max(u, low), high)
        voltage = d.C_V @ x + d.D_V * applied
        clipped = min(max(voltage, d.voltage_limits[0]), d.voltage_limits[1])
        self.z_pred = self._F @ z + self._Bz * applied + self._Gz * (clipped - voltage)
        return self.operating_current_A + applied

    def linear_system(self):
        """The law without its constraints, (r, y, i_meas) → u, state ẑ[k|k−1] (module docstring)."""
        import control

        d, n = self.design, self._n
        correct = np.eye(n + 1) - d.M @ self._H  # ẑ[k|k] = (I − M·H)·ẑ⁻ + M·(y, I)
        K = d.linear_law[: n + 1]  # on ẑ[k|k] = (x, d)
        k_r = d.linear_law[n + 1]
        # u = K·ẑ[k|k] + k_r·r = K(I − MH)ẑ⁻ + K·M·(y, I) + k_r·r
        C_out = (K @ correct)[None, :]
        D_out = np.concatenate([[k_r], K @ d.M])[None, :]
        # ẑ⁺ = F·ẑ[k|k] + B_z·u
        A_cl = self._F @ correct + np.outer(self._Bz, C_out[0])
        B_cl = np.hstack([np.zeros((n + 1, 1)), self._F @ d.M]) + np.outer(self._Bz, D_out[0])
        return control.ss(A_cl, B_cl, C_out, D_out, d.dt, inputs=["r", "y", "i_meas"], outputs=["u"], name="MPC")
