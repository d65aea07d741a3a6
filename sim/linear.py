"""The linearised closed loop: a controller's linear form, the current loop and the twin.

Signals are deviations from the operating point.  Everything here is assembled from the
implemented blocks' own coefficients (``controllers.linear``) and the twin's linearisation,
so an analysis of it is an analysis of the implementation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from maglev.controllers.current import CurrentLoop
from maglev.controllers.linear import controller_system

#: The chain's outputs a design may ask for (``plant_chain(..., outputs=...)``), deviations from
#: the operating point: the gap [m], the coil current [A], the amplifier's voltage [V] and the
#: current loop's PI integral [V].
CHAIN_OUTPUTS = ("gap_m", "current_A", "voltage_V", "pi_integral_V")

#: The chain's states after its ``n`` command-delay states ``command_delay_j_A`` (u[k − j],
#: j = 1 … n): the PI's integral s [V], then the twin's Δx_b [m], Δẋ_b [m/s], ΔI [A].
CHAIN_STATES = ("pi_integral_V", "gap_m", "velocity_m_s", "current_A")


def plant_system(A: np.ndarray, B: np.ndarray, dt: float) -> control.StateSpace:
    """The twin's linearisation (state Δx_b, Δẋ_b, ΔI; input ΔV), ZOH-sampled at ``dt``;
    outputs the gap ``y`` and the current ``i_meas``."""
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    cont = control.ss(A, B, C, np.zeros((2, 1)))
    return control.sample_system(cont, dt, "zoh", inputs=["V"], outputs=["y", "i_meas"], name="plant")


def chain_state_names(command_delay_samples: int) -> list[str]:
    """The chain's state names, in order (``CHAIN_STATES`` after the delay line's)."""
    return [f"command_delay_{j}_A" for j in range(1, command_delay_samples + 1)] + list(CHAIN_STATES)


def plant_chain(
    current_loop: CurrentLoop,
    A: np.ndarray,
    B: np.ndarray,
    command_delay_samples: int = 0,
    outputs: Sequence[str] = ("gap_m",),
) -> control.StateSpace:
    """What a position controller drives, its states named: the current command u [A] → z⁻ⁿ →
    Quanser's PI current loop → amplifier → the ZOH-sampled twin (the "plant" G of eq. 10,
    current loop included), in deviations from the operating point, at the loop's period T:

        i*[k] = u[k − n]                       (d_j[k] = u[k − j], d_1⁺ = u, d_j⁺ = d_{j−1})
        V[k]  = K_p·(i*[k] − ΔI[k]) + s[k],     s[k+1] = s[k] + K_i·T·(i*[k] − ΔI[k])
        x_p[k+1] = A_d·x_p[k] + B_d·V[k]        x_p = (Δx_b, Δẋ_b, ΔI), (A_d, B_d) = ZOH(A, B)

    the current loop's clamps (0–3 A on i*, ±V_max on V and s) left out: ``chain_limits`` holds
    them.  ``outputs``: which of ``CHAIN_OUTPUTS`` (default the gap alone: u → y, strictly
    proper); the voltage has a direct term K_p·u when n = 0."""
    unknown = [name for name in outputs if name not in CHAIN_OUTPUTS]
    if unknown or not outputs:
        raise ValueError(f"plant_chain outputs = {list(outputs)!r}: each must be one of {list(CHAIN_OUTPUTS)}")
    dt, n = current_loop.dt, command_delay_samples
    kp, ki_T = current_loop.design.kp_V_per_A, current_loop.design.ki_V_per_A_s * dt
    sampled = plant_system(A, B, dt)
    Ad, Bd = np.asarray(sampled.A, dtype=float), np.asarray(sampled.B, dtype=float)[:, 0]
    size = n + 4
    s, xb, current = n, n + 1, n + 3  # indices of the PI integral, the gap, the current
    # i* = E·x + F·u: the oldest delay state, or u itself without a delay
    E, F = np.zeros(size), 0.0
    if n:
        E[n - 1] = 1.0
    else:
        F = 1.0
    voltage_x = kp * E
    voltage_x[current] -= kp
    voltage_x[s] += 1.0
    Ach, Bch = np.zeros((size, size)), np.zeros(size)
    if n:
        Bch[0] = 1.0
        Ach[1:n, : n - 1] = np.eye(n - 1)
    Ach[s] = ki_T * (E - np.eye(size)[current])
    Ach[s, s] += 1.0
    Bch[s] = ki_T * F
    Ach[xb:, :] = np.outer(Bd, voltage_x)
    Ach[xb:, xb:] += Ad
    Bch[xb:] = Bd * kp * F
    rows = {
        "gap_m": (np.eye(size)[xb], 0.0),
        "current_A": (np.eye(size)[current], 0.0),
        "voltage_V": (voltage_x, kp * F),
        "pi_integral_V": (np.eye(size)[s], 0.0),
    }
    C = np.array([rows[name][0] for name in outputs])
    D = np.array([[rows[name][1]] for name in outputs])
    return control.ss(
        Ach,
        Bch[:, None],
        C,
        D,
        dt,
        inputs=["current_cmd_A"],
        outputs=list(outputs),
        states=chain_state_names(n),
        name="plant_chain",
    )


def chain_voltage_input(A: np.ndarray, B: np.ndarray, dt: float, command_delay_samples: int = 0) -> np.ndarray:
    """G, how the amplifier's voltage enters the chain's state (``plant_chain``'s order): the ZOH
    input B_d on the twin's states, zero on the delay line and the PI's integral.  A voltage the
    rail clips by δ moves the next state by G·δ."""
    G = np.zeros(command_delay_samples + 4)
    G[command_delay_samples + 1 :] = np.asarray(plant_system(A, B, dt).B, dtype=float)[:, 0]
    return G


def chain_force_input(A: np.ndarray, dt: float, command_delay_samples: int = 0) -> np.ndarray:
    """E, how a force on the ball the model lacks moves the chain's state, in amperes of the
    coil current the force law sees but the coil does not carry: the ZOH-sampled column
    (0, ∂ẍ_b/∂I, 0) of the twin's linearisation, zero on the delay line and the PI's integral."""
    column = np.zeros((3, 1))
    column[1, 0] = A[1, 2]
    E = np.zeros(command_delay_samples + 4)
    E[command_delay_samples + 1 :] = np.asarray(plant_system(A, column, dt).B, dtype=float)[:, 0]
    return E


@dataclass(frozen=True)
class ChainLimits:
    """The limits the chain runs between (absolute values), and the operating point its
    deviations are taken from: Quanser's clamp on the current command and the amplifier's rail.

    In deviations: u_min ≤ u ≤ u_max with u_min,max = I_min,max − I_c0, and
    V_min − V_0 ≤ ΔV ≤ V_max − V_0 with V_0 = (R_c + R_s)·I_c0, the voltage that holds the ball."""

    current_command_A: tuple[float, float]
    voltage_V: tuple[float, float]
    operating_gap_m: float
    operating_current_A: float
    operating_voltage_V: float

    @property
    def command_deviation_A(self) -> tuple[float, float]:
        low, high = self.current_command_A
        return low - self.operating_current_A, high - self.operating_current_A

    @property
    def voltage_deviation_V(self) -> tuple[float, float]:
        low, high = self.voltage_V
        return low - self.operating_voltage_V, high - self.operating_voltage_V


def closed_loop(controller, chain) -> control.StateSpace:
    """The whole loop: controller → (+ d) → ``chain`` (``plant_chain``: command delay, current
    loop, plant) → y, in deviations.

    ``controller`` is a position controller with ``linear_system()``, or that LTI itself
    (inputs r, y; output u; a controller that measures the current has a third input i_meas,
    and the chain then has the outputs gap_m and current_A, in that order, which y stands for
    below).  Inputs ``r`` (reference) and ``d`` (a current disturbance at the
    plant input, as in eq. 10, where G includes the delay); outputs ``y`` (gap) and ``u`` (the
    controller's command).  With the controller x_c⁺ = A_c·x_c + B_r·r + B_y·y,
    u = C_c·x_c + D_r·r + D_y·y and the chain x_p⁺ = A_p·x_p + B_p·(u + d), y = C_p·x_p, the
    state (x_p, x_c) has

        A = [[A_p + B_p·D_y·C_p, B_p·C_c], [B_y·C_p, A_c]],   B = [[B_p·D_r, B_p], [B_r, 0]]
        y = [C_p, 0]·x,   u = [D_y·C_p, C_c]·x + D_r·r
    """
    law = controller if isinstance(controller, control.LTI) else controller_system(controller)
    c, p = control.ss(law), control.ss(chain)
    Ac, Bc, Cc, Dc = (np.asarray(m, dtype=float) for m in (c.A, c.B, c.C, c.D))
    Ap, Bp, Cp, Dp = (np.asarray(m, dtype=float) for m in (p.A, p.B, p.C, p.D))
    if np.any(Dp):
        raise ValueError("closed_loop: the chain must be strictly proper (y[k] cannot depend on u[k])")
    if Cp.shape[0] != Bc.shape[1] - 1:
        raise ValueError(
            f"closed_loop: the controller reads {Bc.shape[1] - 1} measurements, the chain has {Cp.shape[0]}"
        )
    Br, By, Dr, Dy = Bc[:, :1], Bc[:, 1:], Dc[:, :1], Dc[:, 1:]
    nc = Ac.shape[0]
    A = np.block([[Ap + Bp @ Dy @ Cp, Bp @ Cc], [By @ Cp, Ac]])
    B = np.block([[Bp @ Dr, Bp], [Br, np.zeros((nc, 1))]])
    C = np.block([[Cp[:1], np.zeros((1, nc))], [Dy @ Cp, Cc]])
    D = np.block([[np.zeros((1, 2))], [Dr, np.zeros((1, 1))]])
    return control.ss(A, B, C, D, p.dt, inputs=["r", "d"], outputs=["y", "u"], name="closed_loop")


def spectral_radius(system) -> float:
    """max |λ| over the eigenvalues of the interconnection's state matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(system.A)))))


def is_internally_stable(system) -> bool:
    """All eigenvalues of the interconnection's state matrix strictly inside the unit circle."""
    return spectral_radius(system) < 1.0
