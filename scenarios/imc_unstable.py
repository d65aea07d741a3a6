"""Conventional IMC on the twin (paper section 3): unbounded on an unstable plant.

The IMC (Q = G̃₋⁻¹/(λs + 1)², eq. 9) is designed at the operating point itself (9 mm), so its
model is as good as a linear model can be, and the ball starts levitating there in exact
equilibrium with an ideal sensor.  A 0.01 mm output disturbance from 0.5 s to 0.6 s is
enough.  With a perfect model the IMC loop is the open loop Q·G (eq. 6): nothing feeds the
ball's unstable mode back, so the ball's deviation grows like e^(ω_b·t) until it is lost.

Metrics: the status and the time the ball was lost; the gap deviation's growth rate (fitted
on log|x_b − x_b0| between 1 µm and 1 mm, after its last sign change) against ω_b = √(2g/x_b0); and the largest change
of the current command, to show what the paper's "control grows unbounded" becomes here.
"""

from __future__ import annotations

import numpy as np

from maglev.scenarios.scenario import Scenario
from maglev.sim.config import RunConfig
from maglev.sim.fields import nominal_params
from maglev.sim.runner import RunResult, finite_or_none


def imc_metrics(result: RunResult) -> dict:
    c = result.config
    t = result.trace["time_s"]
    signed = result.trace["gap_m"] - c.setpoint_mm * 1e-3
    deviation = np.abs(signed)
    crossings = np.flatnonzero(np.diff(np.sign(signed)) != 0)
    last_crossing_s = t[crossings[-1] + 1] if crossings.size else 0.0
    growing = (t > max(c.disturbance_end_s, last_crossing_s)) & (deviation > 1e-6) & (deviation < 1e-3)
    growth = None
    if np.count_nonzero(growing) > 10:
        growth = float(np.polyfit(t[growing], np.log(deviation[growing]), 1)[0])
    command = result.trace["current_cmd_A"]
    finite = np.isfinite(command)
    return {
        "lost_at_s": result.outcome.t_end_s if not result.outcome.status.ok else None,
        "gap_growth_rate_1_s": growth,
        "ball_pole_rad_s": nominal_params().ball_pole_rad_s(c.setpoint_mm * 1e-3),
        "max_command_change_A": finite_or_none(np.max(np.abs(command[finite] - command[0]))) if finite.any() else None,
    }


SCENARIO = Scenario(
    name="imc-unstable",
    title="Conventional IMC on the unstable plant (paper section 3)",
    description=__doc__.strip(),
    base=RunConfig(
        controller="imc",
        controller_params={"design_gap_mm": 9.0},
        reference="setpoint",
        setpoint_mm=9.0,
        initial="levitating",
        ideal_sensor=True,
        duration_s=5.0,
        disturbance="output",
        disturbance_output_mm=0.01,
        disturbance_start_s=0.5,
        disturbance_end_s=0.6,
    ),
    metrics=imc_metrics,
    quick={"duration_s": 5.0},
)
