"""The linearised closed loop: a controller's linear form, the current loop and the twin.

Signals are deviations from the operating point.  Everything here is assembled from the
implemented blocks' own coefficients (``controllers.linear``) and the twin's linearisation,
so an analysis of it is an analysis of the implementation.
"""

from __future__ import annotations

import control
import numpy as np

from controllers.current import CurrentLoop
from controllers.linear import controller_system, delay_system


def plant_system(A: np.ndarray, B: np.ndarray, dt: float) -> control.StateSpace:
    """The twin's linearisation (state Δx_b, Δẋ_b, ΔI; input ΔV), ZOH-sampled at ``dt``;
    outputs the gap ``y`` and the current ``i_meas``."""
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    cont = control.ss(A, B, C, np.zeros((2, 1)))
    return control.sample_system(cont, dt, "zoh", inputs=["V"], outputs=["y", "i_meas"], name="plant")


def plant_chain(current_loop: CurrentLoop, A: np.ndarray, B: np.ndarray,
                command_delay_samples: int = 0) -> control.InterconnectedSystem:
    """What a position controller drives: its current command ``u`` → z⁻ⁿ → current loop →
    plant → gap ``y`` (the "plant" G of eq. 10, current loop included)."""
    dt = current_loop.dt
    blocks = [
        delay_system(command_delay_samples, dt, "u", "i_star", "command_delay"),
        current_loop.linear_system(),
        plant_system(A, B, dt),
    ]
    return control.interconnect(blocks, inplist=["u"], outlist=["y"], inputs=["u"], outputs=["y"], name="plant_chain")


def closed_loop(controller, current_loop: CurrentLoop, A: np.ndarray, B: np.ndarray,
                command_delay_samples: int = 0) -> control.InterconnectedSystem:
    """The whole loop: controller → (+ d) → z⁻ⁿ → current loop → plant.

    ``controller`` is a position controller with ``linear_system()``, or that LTI itself
    (inputs r, y; output u).  Inputs ``r`` (reference) and ``d`` (a current disturbance at the plant input, as in
    eq. 10, where G includes the delay); outputs ``y`` (gap) and ``u`` (the controller's
    command), in deviations.
    """
    dt = current_loop.dt
    law = controller if isinstance(controller, control.LTI) else controller_system(controller)
    chain = plant_chain(current_loop, A, B, command_delay_samples)
    blocks = [
        law,
        control.summing_junction(["u", "d"], "u_plant", dt=dt, name="d_sum"),
        control.interconnect([chain], inplist=["u"], outlist=["y"], inputs=["u_plant"], outputs=["y"], name="G"),
    ]
    return control.interconnect(blocks, inplist=["r", "d"], outlist=["y", "u"], inputs=["r", "d"], outputs=["y", "u"],
                                name="closed_loop")


def spectral_radius(system) -> float:
    """max |λ| over the eigenvalues of the interconnection's state matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(system.A)))))


def is_internally_stable(system) -> bool:
    """All eigenvalues of the interconnection's state matrix strictly inside the unit circle."""
    return spectral_radius(system) < 1.0
