"""Metrics of a run's trace.  All take SI arrays and return the unit named in their key.

Edge metrics (``edge_response``), for a response y from ``before`` to ``after``, normalised
p = (y − before)/(after − before):

    overshoot [%] = 100·max(0, max p − 1),   peak time = t(max p) − t_edge,
    rise time = t(p ≥ 0.9) − t(p ≥ 0.1),     2 % settling = the last time |p − 1| > 0.02,
    steady error = mean(after − y) over the edge's last 10 %.
"""

from __future__ import annotations

import math

import numpy as np

from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A


def window(t_s: np.ndarray, start_s: float, end_s: float = math.inf) -> np.ndarray:
    """Boolean mask of start ≤ t < end."""
    return (t_s >= start_s) & (t_s < end_s)


def peak_to_peak(x: np.ndarray) -> float:
    return float(np.ptp(x)) if x.size else math.nan


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def max_abs(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else math.nan


def maximum(x: np.ndarray) -> float:
    return float(np.max(x)) if x.size else math.nan


def saturation_times_s(
    current_cmd_A: np.ndarray, voltage_V: np.ndarray, voltage_limit_V: float, dt: float
) -> tuple[float, float]:
    """Time the current command spent outside Quanser's 0–3 A, and the voltage at the rail."""
    low, high = CURRENT_COMMAND_LIMITS_A
    current = np.count_nonzero((current_cmd_A < low) | (current_cmd_A > high)) * dt
    voltage = np.count_nonzero(np.abs(voltage_V) >= voltage_limit_V * (1 - 1e-12)) * dt
    return float(current), float(voltage)


def recovery_time_s(t_s: np.ndarray, error: np.ndarray, after_s: float, band: float) -> float:
    """Time after ``after_s`` until |error| stays within ``band`` for the rest of the run.

    0 if it never leaves the band after ``after_s``; inf if it is outside at the end.
    """
    mask = t_s >= after_s
    outside = np.flatnonzero(np.abs(error[mask]) > band)
    if outside.size == 0:
        return 0.0
    if outside[-1] == np.count_nonzero(mask) - 1:
        return math.inf
    return float(t_s[mask][outside[-1] + 1] - after_s)


def iae(t_s: np.ndarray, error: np.ndarray, dt: float) -> float:
    """∫|e| dt (rectangle rule on the control grid)."""
    return float(np.sum(np.abs(error)) * dt)


def cumulative_power_spectrum(error: np.ndarray, dt: float, segments: int = 4):
    """CPS_e(f) = ∫₀^f S_e(ν) dν, with S_e the one-sided Welch PSD.

    Welch's method with ``segments`` rectangular, non-overlapping segments that tile the
    signal (Bartlett's form; up to segments − 1 trailing samples are dropped) and no
    detrending.  That form keeps Parseval exact: CPS at the Nyquist frequency is the mean
    square of the error, i.e. its variance plus its squared mean.  A Hann taper with 50 %
    overlap biases the total by about 1 % on a tracking error whose 0.015 Hz content is
    slower than any segment.  The integral is Σ S·Δf, the rule Welch's normalisation makes
    exact.

    Returns (f [Hz], S_e [unit²/Hz], CPS [unit²]).
    """
    import scipy.signal

    length = len(error) // segments
    if length < 2:
        raise ValueError(f"cumulative_power_spectrum: {len(error)} samples are too few for {segments} segments")
    f, psd = scipy.signal.welch(
        np.asarray(error[: length * segments]),
        fs=1 / dt,
        window="boxcar",
        nperseg=length,
        noverlap=0,
        detrend=False,
        scaling="density",
    )
    return f, psd, np.cumsum(psd) * (f[1] - f[0])


#: the rise time runs between these fractions of the edge
RISE = (0.1, 0.9)
#: the settling band, a fraction of the edge (2 %)
SETTLING_BAND = 0.02
#: the steady error is the mean over this last fraction of the edge
STEADY_TAIL = 0.1


def edge_response(t_s: np.ndarray, y: np.ndarray, before: float, after: float, edge_s: float) -> dict:
    """The metrics of one edge (module docstring) of ``y`` over ``t_s``, from the edge on
    (SI units in; the keys' units out; the steady error in ``y``'s unit × 1e3, mm for a gap)."""
    p = (y - before) / (after - before)
    peak = int(np.argmax(p))
    low, high = (np.flatnonzero(p >= level) for level in RISE)
    outside = np.flatnonzero(np.abs(p - 1) > SETTLING_BAND)
    tail = t_s >= t_s[0] + (1 - STEADY_TAIL) * (t_s[-1] - t_s[0])
    settled = outside.size == 0 or outside[-1] < len(p) - 1
    return {
        "direction": "up" if after < before else "down",
        "edge_s": edge_s,
        "overshoot_pct": float(100 * max(0.0, p[peak] - 1)),
        "peak_time_s": float(t_s[peak] - edge_s),
        "rise_time_s": float(t_s[high[0]] - t_s[low[0]]) if low.size and high.size else None,
        "settling_time_s": (float(t_s[outside[-1] + 1] - edge_s) if outside.size else 0.0) if settled else None,
        "steady_error_mm": float(np.mean(after - y[tail]) * 1e3),
    }
