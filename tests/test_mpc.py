"""The built-in constrained MPC: its design on the named chain, its linear form, the rail."""

import numpy as np
import pytest

import maglev
from maglev.controllers.linear import controller_system
from maglev.controllers.mpc import MPC, design_mpc
from maglev.sim import registry
from maglev.sim.build import build_controller
from maglev.sim.config import RunConfig

#: a short step test: edges every 0.5 s, so that 1.6 s holds an up, a down and an up edge
SHORT_STEP = {"square_period_s": 1.0, "duration_s": 1.6}


def test_its_linear_model_is_the_unconstrained_law():
    """linear_system() (r, y, i_meas) → u and step() agree for signals that leave every
    constraint inactive, to within the QP's tolerance."""
    import control

    controller = build_controller(RunConfig(controller="mpc"))
    system = controller_system(controller)
    assert list(system.input_labels) == ["r", "y", "i_meas"]
    rng = np.random.default_rng(1)
    n = 300
    r, y, i = 1e-5 * rng.normal(size=n), 1e-5 * rng.normal(size=n), 1e-3 * rng.normal(size=n)
    expected = np.squeeze(
        control.forced_response(system, T=np.arange(n) * controller.dt, U=np.vstack([r, y, i])).outputs
    )
    gap, current = controller.operating_gap_m, controller.operating_current_A
    controller.reset()
    ours = np.array([controller.step(0.0, gap + r[k], gap + y[k], current + i[k], None) - current for k in range(n)])
    np.testing.assert_allclose(ours, expected, atol=1e-3 * np.max(np.abs(expected)))
    assert controller.unsolved == 0


def test_it_knows_the_rail_where_the_lqr_does_not():
    """The step down: the current must fall and then rise again to catch the ball, and the
    amplifier's rail limits how fast; a law that plans inside the rail does not overshoot
    (under 5 %), the LQR without its anti-windup winds up past 50 %."""
    mpc = maglev.run("step", controller="mpc", **SHORT_STEP)
    plain = maglev.run("step", controller="lqr", controller_params={"voltage_anti_windup": False}, **SHORT_STEP)
    assert mpc.status == "ok" and plain.status == "ok"
    assert mpc.metrics["down_overshoot_pct"] < 5.0 < 50.0 < plain.metrics["down_overshoot_pct"]


def test_the_lqr_with_its_rail_aware_filter_at_the_set_point_overshoots_the_step_down_under_20_percent():
    """The LQR's anti-windup on the rail with ``rail_aware_filter``: the integral holds and the
    filter predicts with the voltage the rail lets through, designed where the run holds the ball
    (the step test's 6 mm, not the servo test's 9 mm: ω_b = √(2g/x_b0) is 57 rad/s there, not 47).
    Without the filter's clip (the default), or designed at 9 mm, it overshoots far more."""
    aware = {"rail_aware_filter": True}
    lqr = maglev.run("step", controller="lqr", controller_params=aware, **SHORT_STEP)
    unclipped = maglev.run("step", controller="lqr", **SHORT_STEP)
    at_9mm = maglev.run("step", controller="lqr", controller_params=aware | {"design_gap_mm": 9.0}, **SHORT_STEP)
    assert lqr.status == unclipped.status == at_9mm.status == "ok"
    assert lqr.metrics["down_overshoot_pct"] < 20.0
    assert 2 * lqr.metrics["down_overshoot_pct"] < min(
        unclipped.metrics["down_overshoot_pct"], at_9mm.metrics["down_overshoot_pct"]
    )


def test_a_design_for_the_operating_point_linearises_at_the_runs_set_point():
    """design_gap_mm unset: the LQR and the MPC are designed at setpoint_mm (the EIMC keeps eq. 32's 6 mm)."""
    for name in ("lqr", "mpc"):
        at_7 = build_controller(RunConfig(controller=name, setpoint_mm=7.0))
        told = build_controller(RunConfig(controller=name, setpoint_mm=9.0, controller_params={"design_gap_mm": 7.0}))
        assert at_7.operating_gap_m == told.operating_gap_m == pytest.approx(0.007)
        assert build_controller(RunConfig(controller=name)).operating_gap_m == pytest.approx(0.009)
    assert build_controller(RunConfig(controller="eimc", setpoint_mm=7.0)).operating_gap_m == pytest.approx(0.006)


def test_it_declares_itself():
    assert "mpc" in registry.names()
    assert MPC.label == "MPC" and MPC.measures_current is True
    with pytest.raises(maglev.ConfigError, match="controller.horizon"):
        RunConfig(controller="mpc").with_overrides({"controller.horizon": 3})
    with pytest.raises(maglev.ConfigError, match="horizon_blocks"):
        RunConfig(controller="mpc").with_overrides({"controller.horizon_blocks": 0})


def test_a_bad_design_is_refused():
    controller = build_controller(RunConfig(controller="mpc"))
    d = controller.design
    n = d.A.shape[0]
    good = dict(
        A=np.eye(n),
        B=np.ones((n, 1)),
        C=np.ones((3, n)),
        D=np.zeros((3, 1)),
        dt=1e-3,
        voltage_input=np.ones(n),
        disturbance_input=np.ones(n),
        state_scales=np.ones(n),
        operating_current_A=1.0,
        operating_voltage_V=10.0,
        voltage_limits_V=(-24.0, 24.0),
        gap_error_m=1e-3,
        current_A=0.3,
        horizon=10,
        block=4,
        process_noise_A=0.1,
        disturbance_noise_A=1e-3,
        measurement_noise_m=1e-5,
        current_noise_A=1e-3,
    )
    with pytest.raises(ValueError, match="gap_error_m = -1"):
        design_mpc(**(good | {"gap_error_m": -1.0}))
    with pytest.raises(ValueError, match="horizon = 0"):
        design_mpc(**(good | {"horizon": 0}))
    with pytest.raises(ValueError, match="the first two strictly proper"):
        design_mpc(**(good | {"D": np.ones((3, 1))}))
    with pytest.raises(ValueError, match="state_scales"):
        design_mpc(**(good | {"state_scales": -np.ones(n)}))


@pytest.mark.parametrize("name", ["mpc", "lqr"])
def test_a_heavier_ball_is_lifted_off_the_post(name):
    """A ball 7 % heavier than the design's, on a cooler coil: the rail can lift it (I_c0 at the post
    is below 24 V/(R_c + R_s)), but not with the model's lift-off current.  On the post the model
    does not hold: the MPC's disturbance estimate and the LQR's integral (its rail anti-windup off
    there) raise the current until the ball lifts, within the 1 s the status rules allow."""
    plant = {"mass_kg": 0.0727, "coil_resistance_ohm": 8.9088, "inductance_H": 0.4827}
    result = maglev.run("servo", controller=name, duration_s=2.0, **plant)
    assert result.status == "ok"
    assert result.trace["gap_m"][-1] < 0.0125  # off the post (14 mm) and following the reference down
