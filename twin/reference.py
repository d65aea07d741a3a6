"""A pure-Python reference of the electromagnet plugin's laws, independent of its C code.

Used by the tests to check the plugin, and by the independent ``solve_ivp`` simulation of the
benchmarks.
"""

from __future__ import annotations

import numpy as np


def magnetic_force_N(current_A, gap_m, km: float, min_gap_m: float):
    """F = K_m·I²/(2·x_eff²), x_eff = max(x_b, x_min) (paper eq. 27); pulls the ball up."""
    gap = np.maximum(gap_m, min_gap_m)
    return km * np.square(current_A) / (2.0 * np.square(gap))


def current_derivative_A_s(voltage_V, current_A, inductance_H: float, resistance_ohm: float):
    """dI/dt = (V − (R_c + R_s)·I)/L_c, the coil's first-order law."""
    return (voltage_V - resistance_ohm * current_A) / inductance_H
