"""The stepper is the run loop one tick at a time: the same trajectory to the bit, the same
status at the same tick, and the status rules of ``sim.status`` as the loop's docstring states them."""

import math

import numpy as np
import pytest

from maglev.sim.config import RunConfig
from maglev.sim.loop import simulate
from maglev.sim.runner import prepare
from maglev.sim.status import DROP_MARGIN_M, LIFT_TIMEOUT_S, BallMonitor, RunStatus, check_command
from maglev.sim.stepper import LoopStepper, RunEnded
from maglev.twin.plant import Plant


def _drive(prepared) -> tuple[dict[str, list[float]], LoopStepper]:
    """``prepared``'s controller through a LoopStepper, recording what ``simulate``'s trace holds."""
    plant, controller = prepared.plant, prepared.controller
    stepper = LoopStepper(plant, prepared.current_loop, prepared.config.delay_samples)
    rows = {name: [] for name in ("time_s", "gap_m", "gap_meas_m", "current_A", "current_cmd_A", "voltage_V")}
    for ref in prepared.reference_m.tolist():
        t, gap, current = stepper.time_s, plant.gap_m, plant.current_A
        y, _ = stepper.observe(ref)
        if stepper.status is not RunStatus.OK:
            break
        i_cmd = controller.step(t, ref, y)
        voltage = stepper.act(i_cmd)
        for name, value in zip(rows, (t, gap, y, current, i_cmd, voltage)):
            rows[name].append(value)
        if stepper.status is not RunStatus.OK:
            break
    return rows, stepper


@pytest.mark.parametrize(
    "settings",
    [
        {"controller": "piv", "delay_ms": 3.0},  # from the post, noise and ADC on, a command delay
        {"controller": "eimc", "rate_hz": 500.0},  # 2 ms
        {"controller": "lqr", "initial": "levitating", "reference": "setpoint"},
    ],
    ids=["piv-delay", "eimc-500Hz", "lqr-levitating"],
)
def test_the_stepper_reproduces_simulate_bit_for_bit(settings):
    config = RunConfig(duration_s=1.5, seed=4, **settings)
    reference = prepare(config)
    trace, outcome = simulate(
        reference.plant,
        reference.controller,
        reference.current_loop,
        reference.reference_m,
        command_delay_samples=config.delay_samples,
    )
    rows, stepper = _drive(prepare(config))
    assert outcome.status is RunStatus.OK and stepper.status is RunStatus.OK
    for name, values in rows.items():
        np.testing.assert_array_equal(np.asarray(values), trace[name], err_msg=name)


def test_the_stepper_loses_the_ball_when_and_as_simulate_does():
    config = RunConfig(controller="imc", duration_s=3.0, ideal_sensor=True)  # section 3: lost at lift-off
    reference = prepare(config)
    trace, outcome = simulate(reference.plant, reference.controller, reference.current_loop, reference.reference_m)
    rows, stepper = _drive(prepare(config))
    assert outcome.status is not RunStatus.OK
    assert (stepper.status, stepper.message) == (outcome.status, outcome.message)
    assert stepper.time_s == outcome.t_end_s and len(rows["time_s"]) == len(trace)
    with pytest.raises(RunEnded, match=outcome.status.value):
        stepper.act(1.0)


def test_a_non_finite_command_ends_the_run_without_stepping():
    plant = Plant()
    plant.reset_levitating(0.009)
    stepper = LoopStepper(plant)  # no current loop: the command is the voltage
    stepper.observe(0.009)
    state = (plant.time_s, plant.gap_m, plant.current_A)
    stepper.act(math.nan)
    assert stepper.status is RunStatus.DIVERGED and "V_cmd = nan" in stepper.message
    assert (plant.time_s, plant.gap_m, plant.current_A) == state


# ---- the status rules ----------------------------------------------------------------------------
def _monitor(gap_m: float) -> tuple[Plant, BallMonitor]:
    plant = Plant()
    if gap_m >= plant.params.travel_m:
        plant.reset_on_post()
    else:
        plant.reset_levitating(gap_m)
    return plant, BallMonitor(plant)


def test_a_ball_resting_on_the_post_is_lost_only_after_the_lift_timeout():
    plant, monitor = _monitor(0.014)
    travel = plant.params.travel_m
    below_margin = travel - 0.5 * DROP_MARGIN_M  # the reference within the margin: not a request to lift
    assert monitor.check(0.0, below_margin, travel, 0.0, 0.0) is None
    assert monitor.check(5.0, below_margin, travel, 0.0, 0.0) is None
    above = travel - 2 * DROP_MARGIN_M
    assert monitor.check(6.0, above, travel, 0.0, 0.0) is None  # the request starts the clock
    assert monitor.check(6.0 + LIFT_TIMEOUT_S, above, travel, 0.0, 0.0) is None
    status, message = monitor.check(6.0 + LIFT_TIMEOUT_S + 1e-3, above, travel, 0.0, 0.0)
    assert status is RunStatus.BALL_DROPPED and "did not lift off" in message


def test_a_ball_that_was_airborne_has_dropped_the_moment_it_is_on_the_post():
    plant, monitor = _monitor(0.009)
    travel = plant.params.travel_m
    assert monitor.check(0.0, 0.009, 0.0095, 0.1, 1.0) is None
    status, message = monitor.check(0.001, 0.009, travel, 0.1, 0.0)
    assert status is RunStatus.BALL_DROPPED and "fell back" in message


@pytest.mark.parametrize(
    "state, status",
    [
        ((0.0, 0.0, 1.0), RunStatus.HIT_MAGNET),
        ((-1e-5, 0.0, 1.0), RunStatus.HIT_MAGNET),
        ((math.nan, 0.0, 1.0), RunStatus.DIVERGED),
        ((0.009, math.inf, 1.0), RunStatus.DIVERGED),
        ((0.009, 0.0, math.nan), RunStatus.DIVERGED),
    ],
)
def test_the_magnet_face_and_a_non_finite_state_end_a_run(state, status):
    _, monitor = _monitor(0.009)
    assert monitor.check(0.0, 0.009, *state)[0] is status


def test_a_non_finite_command_is_divergence():
    assert check_command(1.0, 5.0) is None
    assert check_command(math.nan, 5.0)[0] is RunStatus.DIVERGED
    assert check_command(1.0, math.inf)[0] is RunStatus.DIVERGED
