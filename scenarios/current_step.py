"""The current loop's own step (Quanser's lab check): the position loop open, the ball on the post.

The position controller is replaced by a fixed command: I_cmd = 0 before ``step_time_s``, then
``step_A``, which holds the ball on the post (lifting it at 14 mm takes 2.0 A).  The PI current
loop was designed for 1.5 % overshoot and a 15 ms peak time (``controllers/current.py``).  Two
steps: 0.1 A with an ideal current sensor, small enough that K_p·ΔI = 22 V stays inside the
±24 V rail (the loop is linear and ``scenarios.specs.current_loop_steps`` predicts it), and 1 A,
where the rail limits the current's slew to 24 V/L_c = 58 A/s.

Metrics, on the true coil current I against the commanded step: overshoot [%] =
100·max(0, max I/I_step − 1), peak time from the step, the 2 % settling time, and the steady
error [A] over the last 20 % of the run.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from maglev.scenarios.metrics import edge_response
from maglev.scenarios.scenario import Scenario, Variant
from maglev.sim.config import RunConfig
from maglev.sim.fields import nominal_params
from maglev.sim.runner import RunResult


class CurrentStepParams(BaseModel):
    """The open-loop command: a current step."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    step_A: float = Field(
        1.0,
        gt=0,
        le=1.9,
        description="the commanded current after the step [A]; below the 2.0 A that lifts the ball off the post",
    )
    step_time_s: float = Field(0.05, ge=0, description="when the command steps [s]")


class CurrentStep:
    """I_cmd = 0 before ``step_time_s``, ``step_A`` from then on: the position loop open."""

    Params = CurrentStepParams
    label = "current step"

    def __init__(self, params: CurrentStepParams, plant):
        self.dt, self.params = plant.dt, params

    def reset(self, initial_gap_m: float | None = None) -> None:
        pass

    def step(self, t_s: float, ref_m: float, gap_meas_m: float) -> float:
        return self.params.step_A if t_s >= self.params.step_time_s - 1e-12 else 0.0


def current_step_metrics(result: RunResult) -> dict:
    params = result.config.controller_params
    if "step_A" not in params or len(result.trace) < 2:  # another controller than the step: nothing to measure
        return {}
    t, current = result.trace["time_s"], result.trace["current_A"]
    after = t >= params["step_time_s"] - 1e-12
    if not after.any():  # the run ended before the step: nothing to measure
        keys = ("overshoot_pct", "peak_time_s", "rise_time_s", "settling_time_s", "steady_error_A", "ball_on_post")
        return dict.fromkeys(keys)
    edge = edge_response(t[after], current[after], 0.0, params["step_A"], float(t[after][0]))
    tail = t >= t[-1] - 0.2 * (t[-1] - t[0])
    return {
        "overshoot_pct": edge["overshoot_pct"],
        "peak_time_s": edge["peak_time_s"],
        "rise_time_s": edge["rise_time_s"],
        "settling_time_s": edge["settling_time_s"],
        "steady_error_A": float(params["step_A"] - current[tail].mean()),
        "ball_on_post": bool(result.trace["gap_m"].min() >= nominal_params().on_post_gap_m),
    }


SCENARIO = Scenario(
    name="current-step",
    title="The current loop's step response, the ball held on the post (Quanser's lab check)",
    description=__doc__.strip(),
    base=RunConfig(
        controller="maglev.scenarios.current_step:CurrentStep",
        reference="setpoint",
        setpoint_mm=14.0,
        initial="post",
        duration_s=0.3,
    ),
    metrics=current_step_metrics,
    variants=(
        Variant("0.1 A step, linear", "step-0.1a", {"controller.step_A": 0.1, "ideal_sensor": True}),
        Variant("1 A step, on the 24 V rail", "step-1a", {"controller.step_A": 1.0}),
    ),
    quick={"duration_s": 0.3},
    fixed_controller="its position loop is open: the command is a fixed current step",
)
