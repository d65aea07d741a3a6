"""An independent simulation of the closed loop with ``scipy.integrate.solve_ivp``.

This is what a user would write without the twin: the ball and coil as one ODE, integrated
between controller ticks with the coil voltage held.  It shares no plant code with the twin
(no MuJoCo, no ``twin`` import): the equations and Quanser's constants are written out here.
The controllers are the project's own, since the point is the plant.

    dx/dt = v,   dv/dt = g − K_m·I²/(2·M·x²),   dI/dt = (V − R·I)/L

The post is a hard stop at x = T_b (the ball rests there until the magnet pulls harder than
gravity); the run stays away from the magnet face.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

# Quanser's values (config_maglev.m), typed here on purpose: an independent model
KM, MASS, G, L, R, RS, TRAVEL = 6.5308e-5, 0.068, 9.81, 0.4125, 11.0, 1.0, 0.014
RAIL = 24.0


def _rhs(t, state, voltage):
    x, v, i = state
    return [v, G - KM * i * i / (2 * MASS * x * x), (voltage - R * i) / L]


def simulate_independent(controller, current_loop, reference_m: np.ndarray, dt: float,
                         rtol: float = 1e-9, atol: float = 1e-12) -> np.ndarray:
    """The true gap at every tick [m], the ball starting at rest on the post."""
    state = np.array([TRAVEL, 0.0, 0.0])
    controller.reset(TRAVEL)
    current_loop.reset()
    gaps = np.empty(len(reference_m))
    for k, ref in enumerate(reference_m):
        gaps[k] = state[0]
        command = controller.step(k * dt, ref, state[0])
        voltage = min(max(current_loop.step(command, state[2]), -RAIL), RAIL)
        solution = solve_ivp(_rhs, (0.0, dt), state, args=(voltage,), rtol=rtol, atol=atol, method="RK45")
        state = solution.y[:, -1]
        if state[0] >= TRAVEL:  # on the post: it pushes back, the ball rests
            state[0], state[1] = TRAVEL, min(state[1], 0.0)
    return gaps
