"""Metrics of a run's trace.  All take SI arrays and return the unit named in their key."""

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
