"""Reference trajectories, sampled on the control grid.

Eq. (37), the servo pattern (mm, t in s), centred at the set-point T_b = 9 mm:

    r*(t) = 9 + sin(2π·0.015t) + 0.5·sin(2π·0.5t + sin(2π·0.7t))

The ball starts on the post (14 mm) and the reference moves toward r* no faster than
5 mm/s (Quanser's slew limit, the paper's "|ṙ| ≤ 5 mm"):

    r[0] = x_start,   r[k] = r[k−1] + clip(r*[k] − r[k−1], −Ṙ·T, Ṙ·T)

r* itself never moves faster than 3.9 mm/s, so once r has met r* it stays on it.
"""

from __future__ import annotations

import numpy as np

#: eq. (37)'s slow sine, its phase-modulated carrier and the modulation [Hz]
SERVO_SLOW_HZ, SERVO_CARRIER_HZ, SERVO_MODULATION_HZ = 0.015, 0.5, 0.7
#: the carrier's instantaneous frequency peaks at 0.5 + 0.7 Hz (modulation index 1): the pattern's fastest
SERVO_FASTEST_HZ = SERVO_CARRIER_HZ + SERVO_MODULATION_HZ


def servo_pattern_mm(t_s: np.ndarray, centre_mm: float = 9.0) -> np.ndarray:
    """r*(t) of eq. (37) [mm]."""
    t = np.asarray(t_s, dtype=float)
    carrier = 2 * np.pi * SERVO_CARRIER_HZ * t + np.sin(2 * np.pi * SERVO_MODULATION_HZ * t)
    return centre_mm + np.sin(2 * np.pi * SERVO_SLOW_HZ * t) + 0.5 * np.sin(carrier)


def square_wave_mm(t_s: np.ndarray, centre_mm: float, amplitude_mm: float, period_s: float) -> np.ndarray:
    """r*(t) = c + A for the first half of each period, c − A for the second [mm]: the ball
    is stepped up (the gap shrinks) at t = (k + ½)·T and down at t = k·T."""
    phase = np.mod(np.asarray(t_s, dtype=float), period_s) / period_s
    return centre_mm + np.where(phase < 0.5, amplitude_mm, -amplitude_mm)


def step_edges(t_s: np.ndarray, target: np.ndarray) -> list[tuple[int, float]]:
    """(sample, size [unit of target]) of every step of a piecewise-constant target."""
    jumps = np.flatnonzero(np.diff(target) != 0) + 1
    return [(int(k), float(target[k] - target[k - 1])) for k in jumps]


def slew_limited(target: np.ndarray, start: float, max_step: float) -> np.ndarray:
    """r[k] = r[k−1] + clip(target[k] − r[k−1], ±max_step), r[−1] = start."""
    out = np.empty(len(target))
    r = start
    for k, goal in enumerate(np.asarray(target, dtype=float).tolist()):
        r += min(max(goal - r, -max_step), max_step)
        out[k] = r
    return out


def join_time_s(reference: np.ndarray, target: np.ndarray, t_s: np.ndarray) -> float:
    """The first time the slew-limited reference meets its target (the end of the approach)."""
    on_target = np.flatnonzero(np.abs(reference - target) < 1e-12)
    return float(t_s[on_target[0]]) if on_target.size else float("inf")
