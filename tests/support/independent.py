"""An independent simulation of the closed loop with ``scipy.integrate.solve_ivp``.

This is what a user would write without the twin: the ball and coil as one ODE, integrated
between controller ticks with the coil voltage held.  It shares no plant code with the twin
(no MuJoCo, no ``twin`` import): the equations and Quanser's constants are written out here.
The controllers are the project's own, since the point is the plant.

    dx/dt = v,   dv/dt = g − K_m·I²/(2·M·x²),   dI/dt = (V − R·I)/L

and, for a rig beyond that ideal law (``Rig``; each term off by default), the published forms of
an electromagnet's departures (docs/plant.md names their sources):

    F = K_m·I²/((1 + β·I²)·2·(x + x_0)²)·(x_r/(x + x_0))^(n − 2),   x_r = 9 mm
    L(x)·dI/dt = V − (R + Ṙ·t)·I − I·L'(x)·ẋ,   L(x) = L + L_1/(1 + x/a)
    V_sensor = (u + c·u²)/K_s + n,   u = T_b − x − x_o

The post is a hard stop at x = T_b (the ball rests there until the magnet pulls harder than
gravity, and a ball that reaches it stops dead); the run stays away from the magnet face.

``record_independent`` also plays a rig for calibration tests: perturbed constants, a sensor
with its own gain, offset, noise and 12-bit ADC, a transport delay on the current command,
and the readings a DAQ logs.  Its sensor and ADC are written out here too:

    V = (T_b − x − x_o)/K_s + n,  V_meas = q·round(V/q) (±10 V, 12 bits),  x_meas = T_b − K_r·V_meas
    I_meas = q·round(R_s·I/q)/R_s
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

# Quanser's values (config_maglev.m), typed here on purpose: an independent model
KM, MASS, G, L, R, RS, TRAVEL = 6.5308e-5, 0.068, 9.81, 0.4125, 11.0, 1.0, 0.014
RAIL = 24.0
#: Quanser's sensor gain, the one the software reads volts with [m/V]; the ADC: ±10 V, 12 bits
K_READOUT, ADC_RANGE_V, ADC_BITS = 2.83e-3, 10.0, 12


#: the gap at which K_m holds when the force's exponent is not 2 [m]
REFERENCE_GAP = 0.009


@dataclass(frozen=True)
class Rig:
    """A rig's departures from the ideal law (module docstring), SI; the defaults are the ideal rig."""

    gap_offset_m: float = 0.0
    exponent: float = 2.0
    saturation_per_A2: float = 0.0
    inductance_gap_H: float = 0.0
    inductance_gap_length_m: float = 0.005
    resistance_drift_ohm_per_s: float = 0.0
    sensor_quadratic_per_m: float = 0.0


IDEAL = Rig()


def _rhs(t, state, voltage, km, mass, inductance, resistance, rig=None, t0=0.0):
    x, v, i = state
    if rig is None:  # the ideal rig
        return [v, G - km * i * i / (2 * mass * x * x), (voltage - resistance * i) / inductance]
    xe = x + rig.gap_offset_m
    force = (
        km * i * i / ((1 + rig.saturation_per_A2 * i * i) * 2 * xe * xe) * (REFERENCE_GAP / xe) ** (rig.exponent - 2)
    )
    s = 1 + x / rig.inductance_gap_length_m
    inductance_x = inductance + rig.inductance_gap_H / s
    slope = -rig.inductance_gap_H / (rig.inductance_gap_length_m * s * s)
    r = resistance + rig.resistance_drift_ohm_per_s * (t0 + t)
    return [v, G - force / mass, (voltage - r * i - i * slope * v) / inductance_x]


def _adc(volts: float) -> float:
    q = 2 * ADC_RANGE_V / 2**ADC_BITS
    return q * min(max(round(volts / q), -(2 ** (ADC_BITS - 1))), 2 ** (ADC_BITS - 1) - 1)


def record_independent(
    controller,
    current_loop,
    reference_m: np.ndarray,
    dt: float,
    *,
    km: float = KM,
    mass_kg: float = MASS,
    inductance_H: float = L,
    resistance_ohm: float = R,
    sensor_gain_m_per_V: float = K_READOUT,
    sensor_offset_m: float = 0.0,
    noise_std_m: float = 0.0,
    ideal_sensor: bool = True,
    delay_samples: int = 0,
    seed: int = 0,
    rtol: float = 1e-9,
    atol: float = 1e-12,
    rig: Rig = IDEAL,
    levitating_m: float | None = None,
    velocity_m_s: float = 0.0,
    release: tuple[int, float] | None = None,
) -> dict[str, np.ndarray]:
    """The closed loop from rest on the post; every tick's true and measured signals (SI).

    ``resistance_ohm`` is the total R = R_c + R_s.  With ``ideal_sensor`` the controllers see
    the true gap and current (as ``simulate_independent`` always has); otherwise the sensor of
    the module docstring, with noise σ = ``noise_std_m`` expressed as gap.  ``rig``: the rig's
    departures from the ideal law.  ``levitating_m``: start at that gap with the current that
    holds the ball there (the controller starts from there too) instead of on the post, moving at
    ``velocity_m_s`` (negative: up, towards the magnet: a launch).
    ``release`` = (k, V): from tick k on the amplifier puts out V regardless of the loops (a
    launch: the ball dropped, or thrown at the magnet, and left to land on the post).
    """
    rng = np.random.default_rng(seed)
    state = np.array([TRAVEL, 0.0, 0.0])
    if levitating_m is not None:
        state = np.array([levitating_m, velocity_m_s, _holding_current(levitating_m, km, mass_kg, rig)])
    controller.reset(float(state[0]))
    current_loop.reset(float(state[2]) * resistance_ohm if levitating_m is not None else 0.0)
    delay = deque([0.0] * delay_samples)
    n = len(reference_m)
    out = {
        name: np.empty(n)
        for name in (
            "time_s",
            "ref_m",
            "gap_m",
            "gap_meas_m",
            "current_A",
            "current_meas_A",
            "current_cmd_A",
            "voltage_V",
        )
    }
    args = (km, mass_kg, inductance_H, resistance_ohm)
    departures = None if rig == IDEAL else rig
    for k, ref in enumerate(np.asarray(reference_m, dtype=float)):
        x, _, i = state
        if ideal_sensor:
            x_meas, i_meas = x, i
        else:
            u = TRAVEL - x - sensor_offset_m
            volts = (u + rig.sensor_quadratic_per_m * u * u) / sensor_gain_m_per_V + rng.normal(
                0.0, noise_std_m / sensor_gain_m_per_V
            )
            x_meas = TRAVEL - K_READOUT * _adc(volts)
            i_meas = _adc(RS * i) / RS
        command = controller.step(k * dt, ref, x_meas)
        delay.append(command)
        voltage = min(max(current_loop.step(delay.popleft(), i_meas), -RAIL), RAIL)
        if release is not None and k >= release[0]:
            voltage = release[1]
        for name, value in (
            ("time_s", k * dt),
            ("ref_m", ref),
            ("gap_m", x),
            ("gap_meas_m", x_meas),
            ("current_A", i),
            ("current_meas_A", i_meas),
            ("current_cmd_A", command),
            ("voltage_V", voltage),
        ):
            out[name][k] = value
        solution = solve_ivp(
            _rhs, (0.0, dt), state, args=(voltage, *args, departures, k * dt), rtol=rtol, atol=atol, method="RK45"
        )
        state = solution.y[:, -1]
        if state[0] >= TRAVEL:  # on the post: it pushes back, the ball rests
            state[0], state[1] = TRAVEL, min(state[1], 0.0)
    return out


def _holding_current(gap_m: float, km: float, mass_kg: float, rig: Rig) -> float:
    """The current whose force holds the ball at ``gap_m``: K_m·I²·h = M·g·(1 + β·I²)."""
    xe = gap_m + rig.gap_offset_m
    h = (REFERENCE_GAP / xe) ** (rig.exponent - 2) / (2 * xe * xe)
    return float(np.sqrt(mass_kg * G / (km * h - mass_kg * G * rig.saturation_per_A2)))


def simulate_independent(
    controller, current_loop, reference_m: np.ndarray, dt: float, rtol: float = 1e-9, atol: float = 1e-12
) -> np.ndarray:
    """The true gap at every tick [m], the ball starting at rest on the post, ideal sensors."""
    return record_independent(controller, current_loop, reference_m, dt, rtol=rtol, atol=atol)["gap_m"]
