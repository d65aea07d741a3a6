"""Where the fit starts, from the data alone, and the samples with the ball resting on the post.

Seeds: R_c and L_c by a linear regression of the coil's exact discretisation, K_m by the mean
force balance, the sensor as Quanser's (or as held).

Samples with the ball resting on the post (``resting_samples``: at the start, before
lift-off, and after the ball is put down) are at the twin's rest gap, T_b plus the contact's
2 µm sink, and pin the sensor's reading there.  Only those in the fitted part are used: the
held-out part is held out whole.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.ndimage

from maglev.calibrate.constants import Constants
from maglev.calibrate.plausibility import SENSOR_TOLERANCE_M
from maglev.calibrate.recording import Recording
from maglev.calibrate.windows import Windows
from maglev.sim.fields import nominal_params


def coil_seed(recording: Recording, sense_resistance_ohm: float) -> tuple[float, float]:
    """(R_c, L_c) from I[k+1] = a·I[k] + b·V[k], a = e^(−R·T/L), b = (1 − a)/R, R = R_c + R_s.

    The coil's exact zero-order-hold discretisation, fitted by linear least squares: a seed
    only, biased by the closed loop (V[k] answers the quantisation error of I_meas[k]; a few %
    on L_c); a fit that is not a first-order lag falls back to the model's values.
    """
    i, v = recording.current_A, recording.voltage_V
    a_matrix = np.column_stack([i[:-1], v[:-1]])
    (a, b), *_ = np.linalg.lstsq(a_matrix, i[1:], rcond=None)
    params = nominal_params()
    if not (0 < a < 1 and b > 0):
        return params.coil_resistance_ohm, params.inductance_H
    resistance = (1 - a) / b
    inductance = -resistance * recording.period_s / math.log(a)
    if resistance <= sense_resistance_ohm:
        return params.coil_resistance_ohm, params.inductance_H
    return resistance - sense_resistance_ohm, inductance


def force_balance_km(gap_m: np.ndarray, current_A: np.ndarray, mass_kg: float, gravity_m_s2: float) -> float:
    """K_m = 2·M·g/mean(I²/x_b²): the mean of M·ẍ_b = M·g − K_m·I²/(2x_b²) over a levitating run."""
    return 2 * mass_kg * gravity_m_s2 / float(np.mean(np.square(current_A / gap_m)))


def seed_constants(recording: Recording, windows: Windows, fitted: Sequence[str], held: Constants) -> Constants:
    """Where the fit starts: R_c, L_c from ``coil_seed``; K_m (or M) from the mean force balance
    over the airborne windows, the gap read through the held sensor; the rest as held."""
    params = nominal_params()
    start = held
    if {"coil_resistance_ohm", "inductance_H"} & set(fitted):
        resistance, inductance = coil_seed(recording, params.sense_resistance_ohm)
        seeds = {"coil_resistance_ohm": resistance, "inductance_H": inductance}
        start = start.replace(**{k: v for k, v in seeds.items() if k in fitted})
    airborne = windows.indices()[windows.airborne].ravel()
    gap = held.true_gap_m(recording.gap_meas_m[airborne])
    km = force_balance_km(gap, recording.current_A[airborne], start.mass_kg, params.gravity_m_s2)
    if "km" in fitted:
        start = start.replace(km=km)
    elif "mass_kg" in fitted:
        start = start.replace(mass_kg=start.mass_kg * start.km / km)  # the same K_m/M
    return start


#: Resting on the post: the measured gap within this of the resting level [m] ...
REST_BAND_M = 0.05e-3
#: ... and varying by at most twice that over ± this [s] ...
REST_FLAT_S = 0.02
#: ... with the magnet's pull K_m·I²/(2·x_meas²) below this fraction of the weight ...
REST_FORCE_FRACTION = 0.8
#: ... and the level within this of T_b (a larger sensor offset is not looked for) [m].
REST_RANGE_M = SENSOR_TOLERANCE_M
#: Fewer resting samples than this are not used.
REST_MIN_SAMPLES = 20


def resting_samples(recording: Recording, km: float, mass_kg: float, gravity_m_s2: float) -> np.ndarray:
    """The samples with the ball resting on the post, where x_b = T_b: before lift-off, or
    after the ball was put down.

    Resting: the magnet's pull K_m·I²/(2·x_meas²) (at the seed K_m) below
    ``REST_FORCE_FRACTION`` of M·g (a levitating ball is held by F = M·g), the measured gap
    flat (spread ≤ 2·``REST_BAND_M`` over ±``REST_FLAT_S``) and within ``REST_BAND_M`` of the
    median of such samples, which must lie within ``REST_RANGE_M`` of T_b.  Empty if there are
    fewer than ``REST_MIN_SAMPLES``.
    """
    gap, current = recording.gap_meas_m, recording.current_A
    travel = nominal_params().travel_m
    half = max(1, int(round(REST_FLAT_S * recording.rate_hz)))
    spread = scipy.ndimage.maximum_filter1d(gap, 2 * half + 1, mode="nearest") - scipy.ndimage.minimum_filter1d(
        gap, 2 * half + 1, mode="nearest"
    )
    with np.errstate(divide="ignore"):
        pull = km * np.square(current / gap) / 2
    candidate = (
        (pull < REST_FORCE_FRACTION * mass_kg * gravity_m_s2)
        & (spread <= 2 * REST_BAND_M)
        & (np.abs(gap - travel) < REST_RANGE_M)
    )
    if candidate.sum() < REST_MIN_SAMPLES:
        return np.empty(0, dtype=int)
    level = float(np.median(gap[candidate]))
    resting = np.flatnonzero(candidate & (np.abs(gap - level) <= REST_BAND_M))
    return resting if resting.size >= REST_MIN_SAMPLES else np.empty(0, dtype=int)
