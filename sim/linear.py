"""The linearised closed loop: a controller's linear form, the current loop and the twin.

Signals are deviations from the operating point.  Everything here is assembled from the
implemented blocks' own coefficients (``controllers.linear``) and the twin's linearisation,
so an analysis of it is an analysis of the implementation.
"""

from __future__ import annotations

import control
import numpy as np

from maglev.controllers.current import CurrentLoop
from maglev.controllers.linear import controller_system, delay_system


def plant_system(A: np.ndarray, B: np.ndarray, dt: float) -> control.StateSpace:
    """The twin's linearisation (state Δx_b, Δẋ_b, ΔI; input ΔV), ZOH-sampled at ``dt``;
    outputs the gap ``y`` and the current ``i_meas``."""
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    cont = control.ss(A, B, C, np.zeros((2, 1)))
    return control.sample_system(cont, dt, "zoh", inputs=["V"], outputs=["y", "i_meas"], name="plant")


def plant_chain(
    current_loop: CurrentLoop, A: np.ndarray, B: np.ndarray, command_delay_samples: int = 0
) -> control.InterconnectedSystem:
    """What a position controller drives: its current command ``u`` → z⁻ⁿ → current loop →
    plant → gap ``y`` (the "plant" G of eq. 10, current loop included)."""
    dt = current_loop.dt
    blocks = [
        delay_system(command_delay_samples, dt, "u", "i_star", "command_delay"),
        current_loop.linear_system(),
        plant_system(A, B, dt),
    ]
    return control.interconnect(blocks, inplist=["u"], outlist=["y"], inputs=["u"], outputs=["y"], name="plant_chain")


def closed_loop(controller, chain) -> control.StateSpace:
    """The whole loop: controller → (+ d) → ``chain`` (``plant_chain``: command delay, current
    loop, plant) → y, in deviations.

    ``controller`` is a position controller with ``linear_system()``, or that LTI itself
    (inputs r, y; output u).  Inputs ``r`` (reference) and ``d`` (a current disturbance at the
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
    Br, By, Dr, Dy = Bc[:, :1], Bc[:, 1:], Dc[:, :1], Dc[:, 1:]
    nc = Ac.shape[0]
    A = np.block([[Ap + Bp @ Dy @ Cp, Bp @ Cc], [By @ Cp, Ac]])
    B = np.block([[Bp @ Dr, Bp], [Br, np.zeros((nc, 1))]])
    C = np.block([[Cp, np.zeros((1, nc))], [Dy @ Cp, Cc]])
    D = np.block([[np.zeros((1, 2))], [Dr, np.zeros((1, 1))]])
    return control.ss(A, B, C, D, p.dt, inputs=["r", "d"], outputs=["y", "u"], name="closed_loop")


def spectral_radius(system) -> float:
    """max |λ| over the eigenvalues of the interconnection's state matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(system.A)))))


def is_internally_stable(system) -> bool:
    """All eigenvalues of the interconnection's state matrix strictly inside the unit circle."""
    return spectral_radius(system) < 1.0
