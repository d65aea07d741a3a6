"""Discrete LQR with integral action and a steady-state Kalman filter (beyond the paper).

Model: the chain a position controller drives, current command u [A] → current loop →
amplifier → ZOH-sampled plant → gap y [m], linearised at (x_b0, I_c0), at the control period T:

    x[k+1] = A·x[k] + B·u[k],   y[k] = C·x[k]        (deviations from x_b0, I_c0)

Integral of the tracking error, and the regulator on the augmented state (python-control's
``dlqr``, weights by Bryson's rule: each quantity divided by the largest value it should take):

    q[k+1] = q[k] + T·(r[k] − y[k])
    [K_x K_q] = dlqr([[A, 0], [−T·C, 1]], [[B], [0]], diag(CᵀC/e_y² + εI, 1/e_q²), 1/e_u²)

Steady-state Kalman filter (``dlqe``, process noise at the plant input, σ_w [A]; measurement
noise σ_v [m], the sensor's noise and the ADC's quantisation q/√12), in its current-estimate
form, M = P·Cᵀ·(C·P·Cᵀ + σ_v²)⁻¹ with P the a-priori covariance:

    x̂[k|k]   = x̂[k|k−1] + M·(y[k] − C·x̂[k|k−1])
    x̂[k+1|k] = A·x̂[k|k] + B·sat(u[k])

Reference feed-forward: (x_r, u_r) = (N_x, N_u)·r, the model's steady state with y = r
([A − I, B; C, 0]·[N_x; N_u] = [0; 1]).  The law:

    u[k] = N_u·r[k] − K_x·(x̂[k|k] − N_x·r[k]) − K_q·q[k],   I_cmd = I_c0 + u

Anti-windup at Quanser's 0–3 A command limit: while the command is clamped, the integrator
holds (conditional integration) and the filter predicts with the clamped command, which is
what the current loop receives.  And on the amplifier's ±24 V rail (``VoltageRail``, from the
chain's voltage output V = C_V·x + D_V·u): while the voltage the estimate predicts,
V̂ = C_V·x̂[k|k] + D_V·sat(u), is beyond the rail, the integrator holds too; optionally
(``filter_clips``) the filter then predicts with the voltage the rail lets through (G: how V
enters the state), while the reading is within ``clip_band_m`` of the design gap (farther, on
the way up from the post, the nominal model's V̂ is far from the voltage a mismatched plant
needs, and predicting with its clip lost balls just after lift-off):

    x̂[k+1|k] = A·x̂[k|k] + B·sat(u[k]) + G·(clip(V̂, V_min, V_max) − V̂)

Neither while the ball rests on the post (a reading within 0.05 mm of it), where the model does
not hold and the integral is what lifts a ball heavier than the model's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A


@dataclass(frozen=True)
class LQRDesign:
    """The gains of the LQR + integral + Kalman design (SI), from a chain model and weights."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt: float
    K_x: np.ndarray
    K_q: float
    M: np.ndarray
    N_x: np.ndarray
    N_u: float
    closed_loop_poles: np.ndarray
    estimator_poles: np.ndarray
    #: the chain's state names, its unit last (``gap_m``, ``velocity_m_s``): K_x's, in order
    state_labels: tuple[str, ...] = ()


def _state_gains(d: LQRDesign) -> list[tuple[str, float, str]]:
    """K_x's rows, each named by its state and in A per the state's unit (its name's suffix:
    gap_m, velocity_m_s, current_A, pi_integral_V); by index where the chain named none."""
    rows = []
    for i, k in enumerate(d.K_x):
        label = d.state_labels[i] if i < len(d.state_labels) else str(i)
        unit = next((u for suffix, u in _STATE_UNITS if label.endswith(suffix)), None)
        rows.append((f"K_x[{label}]", float(k), f"A/{unit}" if unit else "A per state unit"))
    return rows


#: a state name's unit suffix and the unit (longest first: velocity_m_s is m/s, not s)
_STATE_UNITS = (("_m_s", "(m/s)"), ("_m", "m"), ("_A", "A"), ("_V", "V"))


def design_lqr(
    A,
    B,
    C,
    dt: float,
    gap_error_m: float,
    integral_error_m_s: float,
    current_A: float,
    process_noise_A: float,
    measurement_noise_m: float,
    state_weight: float = 1e-9,
    state_labels: Sequence[str] = (),
) -> LQRDesign:
    """LQR + integral action + steady-state Kalman filter on the chain (A, B, C) (module doc);
    ``state_labels`` name its states (python-control's ``state_labels``), for ``describe``."""
    for name, value in (
        ("dt", dt),
        ("gap_error_m", gap_error_m),
        ("integral_error_m_s", integral_error_m_s),
        ("current_A", current_A),
        ("process_noise_A", process_noise_A),
        ("measurement_noise_m", measurement_noise_m),
    ):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"LQR {name} = {value!r}: must be > 0")
    import control

    A, B, C = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C))
    n = A.shape[0]
    if B.shape != (n, 1) or C.shape != (1, n):
        raise ValueError(f"LQR: the chain must be single-input single-output; A {A.shape}, B {B.shape}, C {C.shape}")
    Aa = np.block([[A, np.zeros((n, 1))], [-dt * C, np.ones((1, 1))]])
    Ba = np.vstack([B, np.zeros((1, 1))])
    Q = np.zeros((n + 1, n + 1))
    Q[:n, :n] = C.T @ C / gap_error_m**2 + state_weight * np.eye(n)
    Q[n, n] = 1 / integral_error_m_s**2
    K, _, poles = control.dlqr(Aa, Ba, Q, np.array([[1 / current_A**2]]))
    # the process noise's covariance σ_w²·B·Bᵀ, made exactly symmetric (python-control checks it,
    # and (B·σ²)·Bᵀ can differ from its transpose in the last bit)
    noise = process_noise_A**2 * (B @ B.T)
    _, P, estimator_poles = control.dlqe(A, np.eye(n), C, (noise + noise.T) / 2, np.array([[measurement_noise_m**2]]))
    M = P @ C.T / (C @ P @ C.T + measurement_noise_m**2).item()
    steady = np.linalg.solve(
        np.block([[A - np.eye(n), B], [C, np.zeros((1, 1))]]), np.concatenate([np.zeros(n), [1.0]])
    )
    return LQRDesign(
        A=A,
        B=B,
        C=C,
        dt=dt,
        K_x=np.asarray(K)[0, :n],
        K_q=float(np.asarray(K)[0, n]),
        M=M[:, 0],
        N_x=steady[:n],
        N_u=float(steady[n]),
        closed_loop_poles=np.asarray(poles),
        estimator_poles=np.asarray(estimator_poles),
        state_labels=tuple(state_labels),
    )


@dataclass(frozen=True)
class VoltageRail:
    """The amplifier's rail as the chain sees it, in deviations from the operating point: the
    voltage V = C_V·x + D_V·u, its limits, and G, how V enters the state (``sim.linear``);
    ``filter_clips``: the filter predicts with the voltage the rail lets through too, while the
    reading is within ``clip_band_m`` [m] of the design gap."""

    C_V: np.ndarray
    D_V: float
    G: np.ndarray
    limits_V: tuple[float, float]
    filter_clips: bool = False
    clip_band_m: float = math.inf


class LQR:
    """The discrete LQR + integral + Kalman position controller (module docstring)."""

    label = "LQR"

    def __init__(
        self,
        design: LQRDesign,
        operating_gap_m: float,
        operating_current_A: float,
        current_limits_A: tuple[float, float] = CURRENT_COMMAND_LIMITS_A,
        rail: VoltageRail | None = None,
        post_gap_m: float = math.inf,
    ):
        self.design = design
        self.rail = rail
        self.post_gap_m = post_gap_m
        self.dt = design.dt
        self.operating_gap_m = operating_gap_m
        self.operating_current_A = operating_current_A
        self.current_limits_A = current_limits_A
        d = design
        self._A, self._B, self._C, self._M = d.A, d.B[:, 0], d.C[0], d.M
        self._Kx, self._Kq, self._Nx, self._Nu = d.K_x, d.K_q, d.N_x, d.N_u
        self.reset()

    def reset(self, initial_gap_m: float | None = None) -> None:
        """The estimate at rest at ``initial_gap_m`` (the model's steady state there), the integral
        at zero: the first command is the model's equilibrium current there (a bumpless start)."""
        y0 = 0.0 if initial_gap_m is None else initial_gap_m - self.operating_gap_m
        self.x_pred = self._Nx * y0
        self.integral = 0.0
        self.integrating = True

    def step(self, t_s: float, ref_m: float, gap_meas_m: float) -> float:
        r = ref_m - self.operating_gap_m
        y = gap_meas_m - self.operating_gap_m
        x = self.x_pred + self._M * (y - self._C @ self.x_pred)
        u = self._Nu * r - self._Kx @ (x - self._Nx * r) - self._Kq * self.integral
        low, high = (limit - self.operating_current_A for limit in self.current_limits_A)
        applied = min(max(u, low), high)
        on_rail, rail = False, self.rail
        if rail is not None and gap_meas_m < self.post_gap_m:  # on the post the model does not hold
            voltage = float(rail.C_V @ x) + rail.D_V * applied
            clipped = min(max(voltage, rail.limits_V[0]), rail.limits_V[1])
            on_rail = clipped != voltage
        self.integrating = applied == u and not on_rail  # conditional integration: hold while either is clamped
        if self.integrating:
            self.integral += self.dt * (r - y)
        self.x_pred = self._A @ x + self._B * applied
        if rail is not None and on_rail and rail.filter_clips and abs(y) < rail.clip_band_m:
            self.x_pred = self.x_pred + rail.G * (clipped - voltage)  # it predicts with the voltage the rail gives
        return self.operating_current_A + float(u)

    def describe(self) -> tuple[dict, list[tuple[str, float, str]]]:
        """(every constant of the law as JSON, table rows of name, value, unit) for ``maglev design
        lqr``: the model, the gains, the operating point, the command limits, and the law's order."""
        d = self.design
        gains = {
            "operating_gap_m": self.operating_gap_m,
            "operating_current_A": self.operating_current_A,
            "current_limits_A": list(self.current_limits_A),
            "A": d.A.tolist(),
            "B": d.B[:, 0].tolist(),
            "C": d.C[0].tolist(),
            "M": d.M.tolist(),
            "K_x": d.K_x.tolist(),
            "K_q": d.K_q,
            "N_x": d.N_x.tolist(),
            "N_u": d.N_u,
            "closed_loop_poles": [[p.real, p.imag] for p in np.asarray(d.closed_loop_poles, dtype=complex)],
            "estimator_poles": [[p.real, p.imag] for p in np.asarray(d.estimator_poles, dtype=complex)],
            "law": [
                "r = ref - operating_gap_m;  y = gap_meas - operating_gap_m",
                "x = x_pred + M*(y - C.x_pred)",
                "u = N_u*r - K_x.(x - N_x*r) - K_q*q",
                "applied = min(max(u, lo - operating_current_A), hi - operating_current_A)",
                "q = q + dt*(r - y), only if applied == u (conditional integration) and, with a rail, "
                "V = C_V.x + D_V*applied is within voltage_limits_V (gap_meas below post_gap_m only)",
                "x_pred = A.x + B*applied;  with filter_clips and |y| < clip_band_m: x_pred += G*(clip(V) - V)",
                "I_cmd = operating_current_A + u",
            ],
            "reset": ["x_pred = N_x*(y0 - operating_gap_m) at the starting gap y0 (0 if none);  q = 0"],
        }
        if self.rail is not None:  # the rail's anti-windup (deviations from the operating point)
            rail = self.rail
            gains["rail"] = {
                "C_V": rail.C_V.tolist(),
                "D_V": rail.D_V,
                "G": rail.G.tolist(),
                "voltage_limits_V": list(rail.limits_V),
                "filter_clips": rail.filter_clips,
                "clip_band_m": rail.clip_band_m if math.isfinite(rail.clip_band_m) else None,
                "post_gap_m": self.post_gap_m,
            }
        rows = [
            ("K_q", d.K_q, "A/(m·s)"),
            ("N_u", d.N_u, "A/m"),
            *_state_gains(d),
            ("operating gap", self.operating_gap_m, "m"),
            ("operating current", self.operating_current_A, "A"),
        ]
        return gains, rows

    def linear_system(self):
        """The law without its clamp, (r, y) → u, state (x̂[k|k−1], q) (module docstring)."""
        import control

        d = self.design
        n = d.A.shape[0]
        correct = np.eye(n) - np.outer(d.M, d.C[0])  # x̂[k|k] = (I − MC)·x̂[k|k−1] + M·y
        Kx = d.K_x[None, :]
        # u = −Kx(I − MC)x̂ − Kq·q + (N_u + Kx·N_x)·r − Kx·M·y
        C_out = np.hstack([-Kx @ correct, [[-d.K_q]]])
        D_out = np.array([[d.N_u + (Kx @ d.N_x).item(), -(Kx @ d.M).item()]])
        # x̂⁺ = A(I − MC)x̂ + A·M·y + B·u;  q⁺ = q + T·(r − y)
        B_u = d.B
        A_cl = np.block([[d.A @ correct + B_u @ C_out[:, :n], B_u @ C_out[:, n:]], [np.zeros((1, n)), np.ones((1, 1))]])
        B_cl = np.block(
            [[B_u @ D_out + np.hstack([np.zeros((n, 1)), (d.A @ d.M)[:, None]])], [np.array([[d.dt, -d.dt]])]]
        )
        return control.ss(A_cl, B_cl, C_out, D_out, d.dt, inputs=["r", "y"], outputs=["u"], name="LQR")
