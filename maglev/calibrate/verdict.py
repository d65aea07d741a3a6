"""Does the model fit?  The residual against the floor the sensor explains, and a drift in it.

The floor is what a right model leaves, the measurement chain alone (``twin.sensor``):

    σ_x,floor = √(σ_n² + q_x²/12),   σ_I,floor = q_I/√12

σ_n the position sensor's noise, q_x = K_r·q its ADC count as gap, q_I = q/R_s the current
ADC's count.  A fit whose residual RMS exceeds ``LACK_OF_FIT_RATIO`` times the floor in either
channel does not fit: the model's structure, a sensor held wrong or a unit is amiss, and its
intervals (which describe noise) are not to be trusted.

Drift: the windows' own initial states absorb a slow offset drift window by window, so it does
not show in the residual's mean; it shows in what the states cannot absorb, the motion and the
samples on the post.  ``uncertainty.drift_test`` is the score test for a linear drift of the
offset left out of the fit; one ``DRIFT_T`` standard errors from zero that moves the reading by
more than ``DRIFT_FRACTION`` of the floor over the fit is reported, with its size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from maglev.calibrate.constants import DRIFT_NAME
from maglev.sim.fields import nominal_params
from maglev.twin.sensor import SensorParams

#: The residual RMS over the floor beyond which the model does not fit.
LACK_OF_FIT_RATIO = 3.0
#: A drift: its slope this many standard errors from zero ...
DRIFT_T = 5.0
#: ... moving the residual by at least this fraction of the gap's floor over the fit.
DRIFT_FRACTION = 0.5


def noise_floor() -> tuple[float, float]:
    """(σ_x,floor [m], σ_I,floor [A]): the sensor's noise and the ADC's quantisation."""
    sensor = SensorParams()
    gap = math.sqrt(sensor.noise_std_m**2 + sensor.count_m**2 / 12)
    current = sensor.lsb_V / nominal_params().sense_resistance_ohm / math.sqrt(12)
    return gap, current


@dataclass(frozen=True)
class Verdict:
    """The residual over the floor per channel, whether the model fits, and any drift."""

    gap_ratio: float
    current_ratio: float
    fits: bool
    drift_mm: float | None
    text: str


def verdict(
    sigma_gap_m: float,
    sigma_current_A: float,
    drift_mm_per_s: float,
    drift_t: float,
    span_s: float,
    ladder_text: str | None = None,
    ladder_fits: bool = True,
) -> Verdict:
    """The fit's verdict from its residual RMS per channel and the drift test
    (``uncertainty.drift_test``: the drift the residual shows [mm/s], its t statistic), and what
    the ladder found (``ladder.verdict_text``; ``ladder_fits`` False: a term is needed that the
    recording cannot name, and the model does not fit)."""
    floor_gap, floor_current = noise_floor()
    gap_ratio = sigma_gap_m / floor_gap if math.isfinite(sigma_gap_m) else 0.0
    current_ratio = sigma_current_A / floor_current
    fits = gap_ratio <= LACK_OF_FIT_RATIO and current_ratio <= LACK_OF_FIT_RATIO
    change_mm = drift_mm_per_s * span_s
    drifts = abs(drift_t) > DRIFT_T and abs(change_mm) * 1e-3 > DRIFT_FRACTION * floor_gap
    floors = (
        f"residual RMS {sigma_gap_m * 1e6:.3g} µm and {sigma_current_A * 1e3:.3g} mA, {gap_ratio:.2g} and "
        f"{current_ratio:.2g} times what the sensor explains ({floor_gap * 1e6:.3g} µm, {floor_current * 1e3:.3g} mA: "
        "its noise and the ADC's quantisation)"
    )
    if fits and not ladder_fits:
        fits = False
        text = f"{ladder_text} ({floors[0].upper()}{floors[1:]}.)"
    elif fits:
        text = f"The model fits: {floors}." + (f" {ladder_text}" if ladder_text else "")
    else:
        text = (
            f"The model does NOT fit: {floors}, more than {LACK_OF_FIT_RATIO:g} times. The intervals describe "
            "noise, not this error, and are not to be trusted: check the units, the sensor's constants held, "
            "and the recording."
        )
    return Verdict(gap_ratio, current_ratio, fits, change_mm if drifts else None, text)


def drift_note(drift_mm: float, span_s: float) -> str:
    """The warning for a drift found in the residual."""
    return (
        f"Drift: the gap residual moves by {drift_mm * 1e3:+.3g} µm over the {span_s:.3g} s fitted "
        f"({drift_mm / span_s * 1e3:+.3g} µm/s), a slow change of the sensor's offset or of the plant that the "
        "constants cannot follow; the intervals are widened by the bootstrap over windows, but the values may "
        f"be biased. Fit it (--fit ...,{DRIFT_NAME}), re-zero the sensor, or calibrate a shorter stretch."
    )
