"""Quanser's lab checks: the step scenario and the current loop's step, against the
specifications and the linearised loop's predictions (scenarios/specs.py)."""

import math

import numpy as np
import pytest

from maglev.scenarios import registry
from maglev.scenarios.metrics import edge_response
from maglev.scenarios.scenario import run_scenario
from maglev.scenarios.specs import current_loop_steps, linear_edge
from maglev.sim.build import design_plant


def test_edge_metrics_of_a_second_order_response():
    """y = 1 − e^(−ζωt)(cos ω_d t + ζ/√(1−ζ²) sin ω_d t): overshoot e^(−ζπ/√(1−ζ²)), peak at π/ω_d."""
    zeta, omega = 0.5, 20.0
    wd = omega * math.sqrt(1 - zeta**2)
    t = np.arange(0, 2, 1e-4)
    y = 1 - np.exp(-zeta * omega * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    m = edge_response(t, 0.001 + 0.002 * y, 0.001, 0.003, 0.0)  # a 2 mm step from 1 mm, as a gap
    assert m["overshoot_pct"] == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=1e-3)
    assert m["peak_time_s"] == pytest.approx(math.pi / wd, abs=2e-4)
    assert m["settling_time_s"] == pytest.approx(4 / (zeta * omega), rel=0.2)  # the 2 % rule of thumb
    assert m["direction"] == "down" and abs(m["steady_error_mm"]) < 1e-6


@pytest.fixture(scope="module")
def current_steps():
    return {v.slug: m for v, _, m in run_scenario(registry.get("current-step"), progress=False).runs}


def test_the_linear_current_step_is_what_the_discrete_loop_predicts(current_steps):
    predicted = current_loop_steps(design_plant(1000.0))["discrete_linear"]
    small = current_steps["step-0.1a"]
    assert small["overshoot_pct"] == pytest.approx(predicted["overshoot_pct"], abs=0.5)
    assert small["peak_time_s"] == pytest.approx(predicted["peak_time_s"], abs=1e-3)
    assert small["overshoot_pct"] > 10 * 1.5  # far from the 1.5 % the poles were placed for: the PI's zero


def test_a_large_current_step_is_slew_limited_by_the_rail(current_steps):
    """dI/dt ≤ (V_max − R·I)/L_c: 10–90 % of 1 A takes at least 0.8 A·L_c/V_max."""
    params = design_plant(1000.0).params
    large = current_steps["step-1a"]
    assert large["rise_time_s"] >= 0.8 * params.inductance_H / params.voltage_limit_V
    assert large["ball_on_post"] and current_steps["step-0.1a"]["ball_on_post"]


@pytest.fixture(scope="module")
def steps():
    scenario = registry.get("step")
    raw = run_scenario(scenario, {"duration_s": 8.0}, progress=False)
    slewed = run_scenario(scenario, {"duration_s": 8.0, "slew_limit": True, "controller": "piv"}, progress=False)
    return {v.slug: (r, m) for v, r, m in raw.runs}, next(iter(slewed.runs))


def test_piv_overshoots_as_its_linearised_loop_predicts_not_as_designed(steps):
    runs, _ = steps
    result, metrics = runs["piv"]
    predicted = linear_edge(result.config, 2.0, slew_limited=False)
    mean = (metrics["up_overshoot_pct"] + metrics["down_overshoot_pct"]) / 2
    assert mean == pytest.approx(predicted["overshoot_pct"], abs=3.0)
    assert mean > 5.0 * 4  # the 5 % specification holds for the placed poles only
    for direction in ("up", "down"):
        assert metrics[f"{direction}_settling_time_s"] == pytest.approx(predicted["settling_time_s"], abs=0.06)
        assert metrics[f"{direction}_peak_time_s"] == pytest.approx(predicted["peak_time_s"], abs=0.015)


def test_the_slew_limit_overshoots_as_predicted(steps):
    _, (_, result, metrics) = steps
    predicted = linear_edge(result.config, 2.0, slew_limited=True)
    for direction in ("up", "down"):
        assert metrics[f"{direction}_overshoot_pct"] == pytest.approx(predicted["overshoot_pct"], abs=2.0)


def test_eimc_steps_without_overshoot_as_eq_14_says(steps):
    """With its model at the 6 mm operating point, the EIMC's r → y is the lag P*·K1 of eq. (14):
    the linearised loop predicts next to no overshoot, and the twin follows it."""
    runs, _ = steps
    result, metrics = runs["eimc"]
    predicted = linear_edge(result.config, 2.0, slew_limited=False, duration_s=3.0)
    assert predicted["overshoot_pct"] < 2.0
    for direction in ("up", "down"):
        assert metrics[f"{direction}_overshoot_pct"] == pytest.approx(predicted["overshoot_pct"], abs=1.0)
        assert metrics[f"{direction}_rise_time_s"] == pytest.approx(predicted["rise_time_s"], rel=0.1)
    assert metrics["edges"] == 3 and not metrics["command_saturated"]
