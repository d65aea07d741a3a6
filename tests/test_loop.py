"""Controllers stepping inside the MuJoCo loop: lift-off, settling, and the loss of the ball."""

import numpy as np
import pytest

from maglev import twin
from maglev.sim.build import build_controller, design_plant
from maglev.sim.config import RunConfig
from maglev.sim.loop import TRACE_COLUMNS, simulate
from maglev.sim.status import RunStatus


def _lift_to_9mm(kind, rate_hz, seconds=4.0):
    plant = twin.Plant(control_period_s=1 / rate_hz, sensor=twin.SensorParams(ideal=True))
    controller = build_controller(RunConfig(controller=kind, rate_hz=rate_hz))
    loop = design_plant(rate_hz).current_loop()
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    reference = np.maximum(0.009, 0.014 - 0.005 * t)  # 5 mm/s slew from the post
    plant.reset_on_post()
    controller.reset(plant.measure_gap_m())
    return plant, simulate(plant, controller, loop, reference)


@pytest.mark.parametrize("rate_hz", [1000.0, 500.0])
@pytest.mark.parametrize("kind", ["piv", "eimc"])
def test_ball_lifts_off_and_settles_at_9mm(kind, rate_hz):
    plant, (trace, outcome) = _lift_to_9mm(kind, rate_hz)
    assert outcome.status is RunStatus.OK
    settled = trace["time_s"] > 3.0
    error = trace["ref_m"][settled] - trace["gap_m"][settled]
    assert np.max(np.abs(error)) < 0.05e-3
    current = trace["current_A"]
    assert current.min() >= -1e-9 and current.max() <= 3.0
    # no saturation in steady state: command inside 0–3 A, voltage inside the rail
    assert np.all((trace["current_cmd_A"][settled] > 0) & (trace["current_cmd_A"][settled] < 3))
    assert np.max(np.abs(trace["voltage_V"][settled])) < plant.voltage_limit_V
    # the held current is the equilibrium current at 9 mm
    assert current[-1] == pytest.approx(plant.params.equilibrium_current_A(0.009), rel=1e-3)


def test_trace_has_every_column_and_one_row_per_sample():
    _, (trace, outcome) = _lift_to_9mm("piv", 1000.0, seconds=0.5)
    assert set(TRACE_COLUMNS) <= set(trace.columns)
    assert len(trace) == 500
    np.testing.assert_allclose(np.diff(trace["time_s"]), 1e-3, rtol=1e-9)
    assert all(np.all(np.isfinite(trace[c])) for c in TRACE_COLUMNS)


def test_conventional_imc_loses_the_ball_at_lift_off():
    _, (trace, outcome) = _lift_to_9mm("imc", 1000.0)
    assert outcome.status in (RunStatus.BALL_DROPPED, RunStatus.HIT_MAGNET, RunStatus.DIVERGED)
    assert outcome.t_end_s < 1.5  # 0.2 s for the reference to leave the post, then at most 1 s of grace
    state = outcome.last_good_state
    assert 0 < state["gap_m"] <= 0.0141 and abs(state["time_s"] - trace["time_s"][-1]) < 1e-12


def test_conventional_imc_loses_a_levitating_ball_after_a_tiny_disturbance():
    """Section 3's claim: started in equilibrium, a 0.01 mm output disturbance is enough."""
    rate = 1000.0
    plant = twin.Plant(sensor=twin.SensorParams(ideal=True))
    controller = build_controller(RunConfig(controller="imc", controller_params={"design_gap_mm": 9.0}))
    loop = design_plant(rate).current_loop()
    n = 5000
    reference = np.full(n, 0.009)
    disturbance = np.zeros(n)
    disturbance[100:200] = 1e-5
    plant.reset_levitating(0.009)
    controller.reset(0.009)
    loop.reset(plant.params.resistance_ohm * plant.current_A)  # the loop at rest
    trace, outcome = simulate(plant, controller, loop, reference, output_disturbance_m=disturbance)
    assert outcome.status in (RunStatus.HIT_MAGNET, RunStatus.BALL_DROPPED, RunStatus.DIVERGED)
    assert outcome.t_end_s < n / rate
    # and without the disturbance it does hold the ball for a while: the loss is the disturbance's
    plant.reset_levitating(0.009)
    controller.reset(0.009)
    loop.reset(plant.params.resistance_ohm * plant.current_A)
    calm, calm_outcome = simulate(plant, controller, loop, reference[:300])
    assert calm_outcome.status is RunStatus.OK
    assert np.max(np.abs(calm["gap_m"] - 0.009)) < 1e-6


def test_command_delay_delays_the_current_command():
    plant = twin.Plant(sensor=twin.SensorParams(ideal=True))
    controller = build_controller(RunConfig(controller="piv"))
    loop = design_plant(1000.0).current_loop()

    class Recorder:
        def __init__(self, inner):
            self.inner, self.dt, self.seen = inner, inner.dt, []

        def step(self, i_cmd, i_meas):
            self.seen.append(i_cmd)
            return self.inner.step(i_cmd, i_meas)

    rec = Recorder(loop)
    plant.reset_on_post()
    controller.reset(plant.gap_m)
    trace, _ = simulate(plant, controller, rec, np.full(50, 0.014), command_delay_samples=7)
    assert rec.seen[:7] == [0.0] * 7
    np.testing.assert_array_equal(rec.seen[7:], trace["current_cmd_A"][:43])


def test_mismatched_periods_are_rejected():
    plant = twin.Plant(control_period_s=2e-3)
    controller = build_controller(RunConfig(controller="piv", rate_hz=1000.0))
    with pytest.raises(ValueError, match="control period"):
        simulate(plant, controller, design_plant(500.0).current_loop(), np.full(10, 0.014))
