"""EIMC against PIV on the servo reference (paper section 6.4, Figs. 9 and 10).

The cumulative power spectrum of the tracking error, CPS_e(f) = ∫₀^f S_e(ν) dν, with S_e the
one-sided Welch PSD (four rectangular segments tiling the window: see
``maglev.scenarios.metrics.cumulative_power_spectrum``), over the tracking window of the servo
scenario.  At the Nyquist frequency it equals the error's mean square (Parseval), which is
its variance to within its squared mean.  Metrics: CPS at 1 Hz and at Nyquist for each controller, and
the variance it should equal.
"""

from __future__ import annotations

import numpy as np

from maglev.scenarios.metrics import cumulative_power_spectrum
from maglev.scenarios.scenario import Scenario, Variant
from maglev.scenarios.servo import servo_metrics, tracking_windows
from maglev.sim.config import RunConfig
from maglev.sim.runner import RunResult

LOW_FREQUENCY_HZ = 1.0
#: the tracking window needs at least this many samples for a spectrum (4 segments)
MIN_SPECTRUM_SAMPLES = 8


def error_spectrum(result: RunResult):
    """(f [Hz], CPS [mm²], the error's variance [mm²]) over the tracking window."""
    _, tracking = tracking_windows(result)
    e_mm = result.error_m[tracking] * 1e3
    f, _, cps = cumulative_power_spectrum(e_mm, result.dt)
    return f, cps, float(np.var(e_mm))


def compare_metrics(result: RunResult) -> dict:
    metrics = servo_metrics(result)
    _, tracking = tracking_windows(result)
    if not result.outcome.status.ok or np.count_nonzero(tracking) < MIN_SPECTRUM_SAMPLES:
        return metrics  # no spectrum of a lost run, or of one too short to track
    f, cps, variance = error_spectrum(result)
    return metrics | {
        "cps_at_1Hz_mm2": float(np.interp(LOW_FREQUENCY_HZ, f, cps)),
        "cps_at_nyquist_mm2": float(cps[-1]),
        "error_variance_mm2": variance,
        "nyquist_hz": float(f[-1]),
    }


def compare_cps(runs) -> dict:
    """The CPS at 1 Hz of every run that has one, and the run with the lowest (by label)."""
    at_1hz = {variant.label: m["cps_at_1Hz_mm2"] for variant, _, m in runs if m.get("cps_at_1Hz_mm2") is not None}
    if len(at_1hz) < 2 or len(at_1hz) < len(runs):
        return {}
    return {"cps_at_1Hz_mm2": at_1hz, "lower_low_frequency_cps": min(at_1hz, key=at_1hz.__getitem__)}


SCENARIO = Scenario(
    name="compare",
    title="Servo tracking, EIMC against PIV (paper Fig. 9)",
    description=__doc__.strip(),
    base=RunConfig(reference="servo", duration_s=60.0),
    metrics=compare_metrics,
    variants=(Variant("EIMC", "eimc", {"controller": "eimc"}), Variant("PIV", "piv", {"controller": "piv"})),
    combine=compare_cps,
    quick={"duration_s": 20.0},
)
