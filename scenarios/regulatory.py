"""Regulatory response (paper section 6.2): set-point 9 mm, a 0.2 mm disturbance 20–22 s,
EIMC at λ = 0.17 and λ = 0.2 side by side.

How the disturbance enters: the paper's "external impulse disturbance with a magnitude of
0.2 mm" is taken as an output (sensor) disturbance, 0.2 mm added to the measured gap from
20 s to 22 s: the controller sees the ball 0.2 mm lower than it is and moves it.  The
physical variant, ``--set disturbance=force``, pushes the ball down with a force pulse
(``disturbance_force_N``, 0.1 N ≈ 15 % of its weight) over the same window; ``input`` adds a
current at the plant input (eq. 10's d).

Metrics, on the true gap from the disturbance's start: the peak deviation |x_b − 9 mm|, the
recovery time after the disturbance ends until |e| stays within a band of three ADC counts
(3·K_B·20 V/4096 = 0.041 mm: one count is 0.0138 mm, so a narrower band is decided by the
sensor's quantisation and noise, not by the loop), and the IAE ∫|e|dt.
"""

from __future__ import annotations

from maglev.scenarios.metrics import iae, max_abs, recovery_time_s, window
from maglev.scenarios.scenario import Scenario, Variant
from maglev.sim.config import RunConfig
from maglev.sim.runner import RunResult, finite_or_none
from maglev.twin.sensor import SensorParams

#: three ADC counts of gap [mm]: the smallest band the measured loop can be said to settle in
RECOVERY_BAND_MM = 3 * SensorParams().count_m * 1e3


def regulatory_metrics(result: RunResult) -> dict:
    """The module docstring's metrics; those of the disturbance are None (shown "—") unless the
    run (its trace: a lost ball's ends at the loss) outlasts the disturbance: a run that stops
    before it, or within it, has no peak, no IAE and no recovery to measure, not zero."""
    c = result.config
    t = result.trace["time_s"]
    e_mm = result.error_m * 1e3
    after = window(t, c.disturbance_start_s)
    before = window(t, c.disturbance_start_s - 5.0, c.disturbance_start_s)
    seen = len(t) > 0 and t[-1] >= c.disturbance_end_s
    return {
        "steady_error_before_mm": finite_or_none(max_abs(e_mm[before])),
        "peak_deviation_mm": finite_or_none(max_abs(e_mm[after])) if seen else None,
        "recovery_time_s": finite_or_none(recovery_time_s(t, e_mm, c.disturbance_end_s, RECOVERY_BAND_MM))
        if seen
        else None,
        "iae_mm_s": finite_or_none(iae(t[after], e_mm[after], result.dt)) if seen else None,
    }


def compare_lambdas(runs) -> dict:
    """Which λ has the smaller peak and the smaller IAE ("tie" where equal), and which rejects
    better: no worse on both and better on one ("neither" when each wins one)."""
    by_label = {v.label: m for v, _, m in runs if v.slug.startswith("lambda-")}
    if len(by_label) != 2:
        return {}
    (a, ma), (b, mb) = sorted(by_label.items())
    if None in (ma["peak_deviation_mm"], mb["peak_deviation_mm"], ma["iae_mm_s"], mb["iae_mm_s"]):
        return {}

    keys = ("peak_deviation_mm", "iae_mm_s")

    def smaller(key):
        return a if ma[key] < mb[key] else b if mb[key] < ma[key] else "tie"

    def dominates(m, other):  # no worse on both, better on one
        return all(m[k] <= other[k] for k in keys) and any(m[k] < other[k] for k in keys)

    better = a if dominates(ma, mb) else b if dominates(mb, ma) else "tie" if ma == mb else "neither"
    return {"smaller_peak_deviation": smaller(keys[0]), "smaller_iae": smaller(keys[1]), "better_rejection": better}


SCENARIO = Scenario(
    name="regulatory",
    title="Regulatory response to a 0.2 mm disturbance, 20–22 s (paper Fig. 7)",
    description=__doc__.strip(),
    base=RunConfig(
        controller="eimc",
        reference="setpoint",
        setpoint_mm=9.0,
        duration_s=30.0,
        disturbance="output",
        disturbance_output_mm=0.2,
        disturbance_start_s=20.0,
        disturbance_end_s=22.0,
    ),
    metrics=regulatory_metrics,
    variants=(
        Variant("λ = 0.17 s", "lambda-0.17", {"controller.lambda_s": 0.17}),
        Variant("λ = 0.2 s", "lambda-0.2", {"controller.lambda_s": 0.2}),
    ),
    combine=compare_lambdas,
    quick={"duration_s": 12.0, "disturbance_start_s": 6.0, "disturbance_end_s": 8.0},
)
