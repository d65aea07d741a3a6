"""The held-out part of the recording, predicted by the twin and scored.

The last ``holdout_fraction`` of the recording (before the final rest on the post, if the run
is put down at the end: those samples pin the offset) is not fitted, not even its samples
resting on the post.  It is cut into windows, the last ending at the span's end so that every
sample is scored, the ball flying or resting (a resting window starts on the post); each window's
state is estimated from its first ``ESTIMATE_S`` (20 ms) with the calibrated constants, and
the rest of the window is predicted.  The score is
NRMSE = ‖y − ŷ‖/‖y − ȳ‖ per channel over the predicted samples (0 is perfect; MATLAB's
``compare`` reports 100·(1 − NRMSE) %), for the calibrated and for the nominal constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from maglev.calibrate.constants import Constants
from maglev.calibrate.recording import Recording
from maglev.calibrate.shooting import Shooting, post_level_gap_m
from maglev.calibrate.windows import TwinBatch, Windows, make_windows

#: Held-out windows: the initial state is estimated from this much of each [s].
ESTIMATE_S = 0.02


@dataclass(frozen=True)
class Validation:
    """The held-out segment: prediction from states estimated on each window's first part.

    NRMSE = ‖y − ŷ‖/‖y − ȳ‖ over the predicted samples, for the gap and the current, with the
    calibrated and with the nominal constants.
    """

    start_s: float
    end_s: float
    windows: int
    estimate_s: float
    horizon_s: float
    nrmse_gap: float
    nrmse_current: float
    nominal_nrmse_gap: float
    nominal_nrmse_current: float
    time_s: np.ndarray = field(repr=False)
    measured_gap_mm: np.ndarray = field(repr=False)
    predicted_gap_mm: np.ndarray = field(repr=False)
    measured_current_A: np.ndarray = field(repr=False)
    predicted_current_A: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class HeldOutPrediction:
    """One set of constants on the held-out windows: x̂_meas [m] and Î [A] (windows × samples),
    the first ``estimate`` samples of each the state estimate's, and the NRMSE of the rest."""

    windows: Windows
    estimate: int
    gap_meas_m: np.ndarray
    current_A: np.ndarray
    nrmse_gap: float
    nrmse_current: float
    rollouts: int


def nrmse(predicted: np.ndarray, measured: np.ndarray) -> float:
    """NRMSE = ‖y − ŷ‖/‖y − ȳ‖ (NaN for no samples)."""
    if predicted.size == 0:
        return math.nan
    return float(np.linalg.norm(predicted - measured) / np.linalg.norm(measured - measured.mean()))


def predict_held_out(
    recording: Recording,
    constants: Constants,
    first: int,
    length: int,
    estimate: int,
    sigma: tuple[float, float],
    nthread: int | None = None,
    drift: tuple[float, float] = (0.0, 0.0),
    stop: int | None = None,
) -> HeldOutPrediction:
    """Windows of ``length`` samples from sample ``first`` on: each window's state estimated from
    its first ``estimate`` samples with ``constants`` held, then the rest predicted by the twin,
    every sample up to ``stop`` (None: the recording's end) scored;
    ``drift`` = (ẋ_o [mm/s], t̄ [s]), a drift of the sensor's offset fitted, carried on."""
    post_level = constants.measured_gap_m(post_level_gap_m())
    end = len(recording) if stop is None else stop
    windows = make_windows(recording, first, end, length, post_level_m=post_level, cover=True)
    head = Windows(windows.start, estimate, windows.airborne)
    with TwinBatch(recording, head, nthread) as batch:
        problem = Shooting(recording, batch, (), constants, *sigma, drift_mm_per_s=drift[0], drift_origin_s=drift[1])
        states = problem.initial_states(problem.solve_states(problem.guess(constants)))
        rollouts = batch.rollouts
    with TwinBatch(recording, windows, nthread) as batch:
        gap, current = batch.run(constants.plant(), *states)
        rollouts += batch.rollouts
    index = windows.indices()
    gap_meas = problem.measured(constants, gap, drift[0], recording.time_s[index] - drift[1])
    horizon = slice(estimate, length)
    return HeldOutPrediction(
        windows=windows,
        estimate=estimate,
        gap_meas_m=gap_meas,
        current_A=current,
        nrmse_gap=nrmse(gap_meas[:, horizon], recording.gap_meas_m[index][:, horizon]),
        nrmse_current=nrmse(current[:, horizon], recording.current_A[index][:, horizon]),
        rollouts=rollouts,
    )


def validate(
    recording: Recording,
    fitted: Constants,
    nominal: Constants,
    span: tuple[int, int],
    length: int,
    estimate: int,
    sigma: tuple[float, float],
    nthread: int | None,
    drift: tuple[float, float] = (0.0, 0.0),
) -> tuple[Validation, int]:
    """The held-out score of the calibrated constants (and drift), and of the nominal ones for comparison."""
    first, stop = span
    calibrated = predict_held_out(recording, fitted, first, length, estimate, sigma, nthread, drift, stop)
    reference = predict_held_out(recording, nominal, first, length, estimate, sigma, nthread, stop=stop)
    index = calibrated.windows.indices()
    validation = Validation(
        start_s=first / recording.rate_hz,
        end_s=stop / recording.rate_hz,
        windows=len(calibrated.windows),
        estimate_s=estimate / recording.rate_hz,
        horizon_s=(length - estimate) / recording.rate_hz,
        nrmse_gap=calibrated.nrmse_gap,
        nrmse_current=calibrated.nrmse_current,
        nominal_nrmse_gap=reference.nrmse_gap,
        nominal_nrmse_current=reference.nrmse_current,
        time_s=recording.time_s[index],
        measured_gap_mm=recording.gap_meas_m[index] * 1e3,
        predicted_gap_mm=calibrated.gap_meas_m * 1e3,
        measured_current_A=recording.current_A[index],
        predicted_current_A=calibrated.current_A,
    )
    return validation, calibrated.rollouts + reference.rollouts
