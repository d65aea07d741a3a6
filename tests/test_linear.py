"""Internal stability from the eigenvalues of the whole interconnection (not one simulation)."""

import numpy as np
import pytest

from maglev import twin
from maglev.controllers.linear import controller_system
from maglev.sim.build import build_controller, design_plant
from maglev.sim.config import RunConfig
from maglev.sim.linear import closed_loop, is_internally_stable, plant_chain
from maglev.twin.linearize import linearize


@pytest.fixture(scope="module", params=[1000.0, 500.0], ids=["1kHz", "500Hz"])
def setup(request):
    rate = request.param
    plant = twin.Plant(control_period_s=1 / rate)
    return rate, plant, {gap: linearize(twin.Plant(control_period_s=1 / rate), gap) for gap in (0.006, 0.009)}


@pytest.mark.parametrize("gap", [0.006, 0.009])
@pytest.mark.parametrize("kind, lam", [("eimc", 0.17), ("eimc", 0.2), ("piv", 0.2), ("lqr", 0.2)])
def test_eimc_and_piv_are_internally_stable(setup, gap, kind, lam):
    rate, plant, lins = setup
    params = {"lambda_s": lam} if kind == "eimc" else {}
    controller = build_controller(RunConfig(controller=kind, controller_params=params, rate_hz=rate))
    system = closed_loop(controller, plant_chain(design_plant(rate).current_loop(), lins[gap].A, lins[gap].B))
    assert is_internally_stable(system)


def test_conventional_imc_is_not_internally_stable(setup):
    rate, plant, lins = setup
    controller = build_controller(RunConfig(controller="imc", rate_hz=rate))
    system = closed_loop(controller, plant_chain(design_plant(rate).current_loop(), lins[0.006].A, lins[0.006].B))
    eig = np.abs(np.linalg.eigvals(system.A))
    assert not is_internally_stable(system)
    # the offending mode is the ball's own unstable pole, carried by the internal model
    omega = lins[0.006].ball_poles_rad_s[1]
    assert eig.max() == pytest.approx(np.exp(omega / rate), rel=1e-3)


@pytest.mark.parametrize("kind", ["eimc", "piv", "imc", "lqr"])
def test_linear_model_is_the_implementation(kind):
    """The python-control model and step() give the same response to the same inputs."""
    controller = build_controller(RunConfig(controller=kind))
    system = controller_system(controller)
    rng = np.random.default_rng(1)
    n = 300
    # small: the commands stay inside 0–3 A and the voltage inside the rail (9.9 V above V_0 at 9 mm)
    r, y = 1e-6 * rng.normal(size=n), 1e-6 * rng.normal(size=n)
    import control

    expected = control.forced_response(system, T=np.arange(n) * controller.dt, U=np.vstack([r, y])).outputs
    op_gap, op_current = (0.0, 0.0)
    if kind == "piv":
        ours = np.array([controller.step(0.0, r[k], y[k]) for k in range(n)])
    else:
        op_gap, op_current = controller.operating_gap_m, controller.operating_current_A
        controller.reset()
        ours = np.array([controller.step(0.0, op_gap + r[k], op_gap + y[k]) - op_current for k in range(n)])
    np.testing.assert_allclose(ours, np.squeeze(expected), rtol=1e-7, atol=1e-9)
