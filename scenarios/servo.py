"""Servo tracking (paper section 6.1): the multi-sine reference of eq. (37).

The ball starts on the post (14 mm); the reference slews at 5 mm/s toward
9 + sin(2π·0.015t) + 0.5·sin(2π·0.5t + sin(2π·0.7t)) mm and follows it from t_join on.

Windows: the initial transient is [0, t_join + 1 s) (the approach and one second to settle
onto the pattern); tracking is [t_join + 1 s, end).  The error is e = r − x_b on the true gap.
"""

from __future__ import annotations

import numpy as np

from maglev.scenarios.metrics import max_abs, maximum, peak_to_peak, rms, saturation_times_s, window
from maglev.scenarios.scenario import Scenario
from maglev.sim.config import RunConfig
from maglev.sim.runner import RunResult, finite_or_none

SETTLE_S = 1.0


def tracking_windows(result: RunResult):
    """(transient mask, tracking mask) on the trace's time grid."""
    t = result.trace["time_s"]
    start = result.join_time_s + SETTLE_S
    return window(t, 0.0, start), window(t, start)


def servo_metrics(result: RunResult) -> dict:
    transient, tracking = tracking_windows(result)
    e_mm = result.error_m * 1e3
    current_s, voltage_s = saturation_times_s(
        result.trace["current_cmd_A"], result.trace["voltage_V"], result.voltage_limit_V, result.dt
    )
    return {
        "join_time_s": finite_or_none(result.join_time_s),
        "tracking_starts_s": finite_or_none(result.join_time_s + SETTLE_S),
        "max_transient_error_mm": finite_or_none(max_abs(e_mm[transient])),
        "tracking_p2p_error_mm": finite_or_none(peak_to_peak(e_mm[tracking])),
        "tracking_rms_error_mm": finite_or_none(rms(e_mm[tracking])),
        "max_current_A": finite_or_none(maximum(result.trace["current_A"])),
        "current_saturation_s": current_s,
        "voltage_saturation_s": voltage_s,
    }


SCENARIO = Scenario(
    name="servo",
    title="Servo tracking of the eq. (37) multi-sine (paper Fig. 6)",
    description=__doc__.strip(),
    base=RunConfig(controller="eimc", reference="servo", duration_s=60.0),
    metrics=servo_metrics,
    quick={"duration_s": 12.0},
)


def predicted_error_m(result: RunResult) -> np.ndarray:
    """The tracking error the linearised loop predicts for this run's reference [m].

    The implemented controller (``controllers.linear``), the current loop and the twin's
    linearisation at the set-point, in deviations from it; r → y by ``forced_response``.
    """
    import control

    from maglev.sim.analysis import linear_loop

    config = result.config
    system = linear_loop(config).system
    r = result.trace["ref_m"] - config.setpoint_mm * 1e-3
    # start at rest at the first reference: the steady state of the loop for a constant r[0]
    response = control.forced_response(
        system, T=result.trace["time_s"], U=np.vstack([r, np.zeros_like(r)]), X0=_rest_state(system, r[0])
    )
    return r - response.outputs[0]


def _rest_state(system, r0: float) -> np.ndarray:
    """x with x = A·x + B·(r0, 0): the loop at rest under a constant reference."""
    a, b = np.asarray(system.A), np.asarray(system.B)
    return np.linalg.lstsq(np.eye(a.shape[0]) - a, b[:, 0] * r0, rcond=None)[0]
