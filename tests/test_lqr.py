"""The LQR + integral + Kalman law: its design equations, its feed-forward and its anti-windup."""

import numpy as np
import pytest

from maglev.controllers.lqr import LQR
from maglev.sim.build import build_controller, design_plant
from maglev.sim.config import RunConfig


@pytest.fixture(scope="module")
def lqr():
    return build_controller(RunConfig(controller="lqr"))


def test_the_feed_forward_is_the_models_steady_state(lqr):
    """(A − I)·N_x + B·N_u = 0 and C·N_x = 1: a constant r is an equilibrium with y = r."""
    d = lqr.design
    np.testing.assert_allclose((d.A - np.eye(len(d.N_x))) @ d.N_x + d.B[:, 0] * d.N_u, 0, atol=1e-9)
    assert (d.C @ d.N_x).item() == pytest.approx(1.0, rel=1e-9)
    # the chain's static gain is the ball's K_b: u_r = r/K_b
    kb = design_plant(1000.0).params.gain_m_per_A
    assert d.N_u == pytest.approx(1 / kb, rel=1e-3)


def test_regulator_and_estimator_are_stable(lqr):
    d = lqr.design
    assert np.max(np.abs(d.closed_loop_poles)) < 1 and np.max(np.abs(d.estimator_poles)) < 1


def test_a_bumpless_start_commands_the_equilibrium_current(lqr):
    """At rest on the post with r = y = 14 mm, the first command is the equilibrium current there,
    which for this plant is exactly linear in the gap (I_c0 = x·√(2Mg/K_m))."""
    plant = design_plant(1000.0)
    lqr.reset(0.014)
    assert lqr.step(0.0, 0.014, 0.014) == pytest.approx(plant.equilibrium_current_A(0.014), rel=1e-3)


def test_the_integral_holds_while_the_command_is_clamped():
    controller = build_controller(RunConfig(controller="lqr", controller_params={"voltage_anti_windup": False}))
    assert controller.rail is None
    controller.reset(0.009)
    clamped = 0
    for _ in range(20):  # a measurement 4 mm off the reference drives the command out of 0–3 A
        before = controller.integral
        command = controller.step(0.0, 0.009, 0.013)
        if not 0.0 <= command <= 3.0:
            clamped += 1
            assert controller.integral == before
        else:
            assert controller.integral == pytest.approx(before - 1e-3 * 4e-3)
    assert clamped > 0
    controller.reset(0.009)
    controller.step(0.0, 0.009, 0.00901)  # a small error, inside the limits: it integrates
    assert controller.integral == pytest.approx(-1e-3 * 1e-5)


def _predicted_voltage_V(controller, t_s, ref_m, gap_meas_m):
    """V̂ = V_0 + C_V·x̂[k|k] + D_V·sat(u): what the step's rail check sees (the absolute voltage)."""
    x = controller.x_pred + controller._M * (
        gap_meas_m - controller.operating_gap_m - controller._C @ controller.x_pred
    )
    r = ref_m - controller.operating_gap_m
    u = controller._Nu * r - controller._Kx @ (x - controller._Nx * r) - controller._Kq * controller.integral
    low, high = (limit - controller.operating_current_A for limit in controller.current_limits_A)
    rail = controller.rail
    operating_V = design_plant(1000.0).chain_limits(controller.operating_gap_m).operating_voltage_V
    return operating_V + float(rail.C_V @ x) + rail.D_V * min(max(u, low), high)


def test_the_integral_holds_while_the_predicted_voltage_is_on_the_rail():
    """A 1 mm step of the reference: the command stays inside 0–3 A, but the voltage it asks
    of the amplifier is past ±24 V for a few periods, and there the integral holds."""
    controller = build_controller(RunConfig(controller="lqr"))
    controller.reset(0.009)
    on_rail = held = 0
    for k in range(30):
        before = controller.integral
        beyond = abs(_predicted_voltage_V(controller, k * 1e-3, 0.010, 0.009)) > 24.0
        command = controller.step(k * 1e-3, 0.010, 0.009)
        assert 0.0 <= command <= 3.0
        on_rail += beyond
        if beyond:
            held += controller.integral == before
        else:
            assert controller.integral == pytest.approx(before + 1e-3 * 1e-3)
    assert on_rail > 0 and held == on_rail


def test_the_rail_changes_nothing_where_it_does_not_bind():
    """Small signals never reach ±24 V: with and without the rail's anti-windup, the same commands."""
    with_rail = build_controller(RunConfig(controller="lqr"))
    without = build_controller(RunConfig(controller="lqr", controller_params={"voltage_anti_windup": False}))
    rng = np.random.default_rng(0)
    for controller in (with_rail, without):
        controller.reset(0.009)
    for k in range(200):
        y = 0.009 + 1e-6 * rng.normal()  # at 9 mm the rail is 9.9 V above V_0: larger noise reaches it
        assert with_rail.step(k * 1e-3, 0.009, y) == without.step(k * 1e-3, 0.009, y)


def test_the_filter_predicts_with_the_rails_voltage_only_within_its_band():
    """rail_aware_filter: a reading beyond rail_filter_band_mm of the design gap (a ball on its way
    up from the post) predicts as the plain filter does; within it, with the clipped voltage."""
    params = {"rail_aware_filter": True, "rail_filter_band_mm": 1.0, "design_gap_mm": 9.0}
    aware = build_controller(RunConfig(controller="lqr", controller_params=params))
    plain = build_controller(RunConfig(controller="lqr", controller_params=params | {"rail_aware_filter": False}))
    for gap_m, same in ((0.0115, True), (0.0095, False)):  # 2.5 mm and 0.5 mm below the design gap
        for controller in (aware, plain):
            controller.reset(0.009)
            controller.step(0.0, 0.009, gap_m)  # a large error: the voltage asked for is beyond the rail
        assert not aware.integrating and not plain.integrating  # both hold the integral on the rail
        assert np.array_equal(aware.x_pred, plain.x_pred) is same, gap_m


def test_it_declares_itself_and_its_parameters():
    assert LQR.label == "LQR"
    with pytest.raises(ValueError, match="controller.q_gap"):
        RunConfig(controller="lqr").with_overrides({"controller.q_gap": 1.0})


def test_a_batch_of_rail_aware_lqrs_is_their_single_runs():
    """BatchLQR repeats the rail's anti-windup (the integral's hold, the filter's clip, the post)."""
    from maglev.sim.batch import simulate_batch
    from maglev.sim.runner import run

    square = {"reference": "square", "setpoint_mm": 6.0, "square_amplitude_mm": 1.0, "square_period_s": 1.0}
    configs = [  # a 0.5 mm band: the ±1 mm edges leave it, the filter's clip stops and starts again
        RunConfig(
            controller="lqr",
            controller_params={"rail_aware_filter": True, "rail_filter_band_mm": band},
            duration_s=1.2,
            seed=s,
            **square,
        )
        for s, band in ((1, 2.0), (2, 0.5))
    ]
    for config, member in zip(configs, simulate_batch(configs)):
        alone = run(config, progress=False)
        assert member.controller_label == "LQR" and alone.outcome.status.ok
        np.testing.assert_allclose(member.trace["current_cmd_A"], alone.trace["current_cmd_A"], rtol=1e-12, atol=1e-15)
