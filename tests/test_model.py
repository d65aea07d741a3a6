"""The twin's physics against first principles (thresholds from the issue and the physics)."""

import math

import mujoco
import numpy as np
import pytest

from maglev import twin


def test_equilibrium_at_6mm(plant):
    p = plant.params
    current = p.equilibrium_current_A(0.006)
    assert current == pytest.approx(0.8576, rel=1e-3)
    plant.reset_levitating(0.006)
    assert abs(plant.data.qacc[plant._qvel]) < 1e-6
    assert plant.current_A == current


def test_coil_step_response(plant):
    """I(t) = V/R·(1 − e^(−t/τc)), τc = L/(Rc+Rs) = 37.5 ms, within 0.5 %."""
    p = plant.params
    assert p.coil_time_constant_s == pytest.approx(0.0375, rel=1e-12)
    plant.reset_on_post()
    voltage = 5.0
    for _ in range(150):
        plant.step(voltage)
        expected = voltage / p.resistance_ohm * (1 - math.exp(-plant.time_s / 0.0375))
        assert plant.current_A == pytest.approx(expected, rel=5e-3)


def test_free_fall_from_2mm(plant):
    """With I = 0 the gap grows as ½·g·t² (within 0.1 %) until the ball meets the post."""
    g = plant.params.gravity_m_s2
    plant.reset_levitating(0.002)
    plant.data.act[plant._act] = 0.0
    drop = plant.params.travel_m - 0.002
    while True:
        plant.step(0.0)
        fallen = plant.gap_m - 0.002
        if plant.on_post or fallen >= drop:
            break
        assert fallen == pytest.approx(0.5 * g * plant.time_s**2, rel=1e-3)
    assert plant.time_s == pytest.approx(math.sqrt(2 * drop / g), abs=2 * plant.control_period_s)


def test_ball_settles_on_the_post_and_lifts_off(plant):
    plant.reset_levitating(0.010)
    plant.data.act[plant._act] = 0.0
    for _ in range(500):
        plant.step(0.0)
    assert plant.on_post
    assert plant.gap_m == pytest.approx(0.014, abs=5e-5)
    assert abs(plant.velocity_m_s) < 1e-6
    # 2 A pulls harder than gravity at 14 mm (I_c0(14 mm) = 2.0 A): it must leave the post
    p = plant.params
    lift_current = 1.2 * p.equilibrium_current_A(p.travel_m)
    for _ in range(300):
        plant.step(p.resistance_ohm * lift_current)
        if plant.gap_m < p.travel_m - 1e-3:
            break
    assert not plant.on_post
    assert plant.velocity_m_s < 0


def test_ball_strikes_the_magnet_and_stays_finite(plant):
    plant.reset_levitating(0.002)
    plant.data.act[plant._act] = 3.0
    p = plant.params
    struck_at = None
    for _ in range(500):
        plant.step(p.resistance_ohm * 3.0)
        assert plant.state_finite and math.isfinite(plant.force_N)
        if plant.touching_magnet and struck_at is None:
            struck_at = plant.time_s
    assert struck_at is not None and struck_at < 0.05
    assert plant.touching_magnet
    assert plant.gap_m < 1e-3


def test_external_force_moves_the_ball_down(plant):
    plant.reset_levitating(0.006)
    plant.apply_force(0.1)
    mujoco.mj_forward(plant.model, plant.data)
    assert plant.data.qacc[plant._qvel] == pytest.approx(0.1 / plant.params.mass_kg, rel=1e-6)


def _open_loop_flight(timestep_s):
    """50 ms from 6 mm with 10 % more than I_c0: coil transient and ball flight, no contact."""
    plant = twin.Plant(
        model=twin.load_model(timestep_s=timestep_s), control_period_s=1e-3, sensor=twin.SensorParams(ideal=True)
    )
    plant.reset_levitating(0.006)
    voltage = 1.1 * plant.data.ctrl[plant._actuator]
    out = []
    for _ in range(50):
        plant.step(voltage)
        out.append((plant.gap_m, plant.current_A))
    return np.array(out)


def test_timestep_convergence():
    """Halving the model's 1 ms step moves the trajectory by ≪ one ADC count (13.8 µm)."""
    coarse = _open_loop_flight(1e-3)
    fine = _open_loop_flight(5e-4)
    assert coarse[-1, 0] < 0.006 - 1e-4  # the ball really moved
    assert np.max(np.abs(coarse[:, 0] - fine[:, 0])) < 1e-7
    assert np.max(np.abs(coarse[:, 1] - fine[:, 1])) < 1e-6


def test_control_period_must_be_a_multiple_of_the_timestep():
    with pytest.raises(ValueError, match="control_period_s"):
        twin.Plant(control_period_s=1.5e-3)
    with pytest.raises(ValueError, match="control_period_s"):
        twin.Plant(control_period_s=0.0)
    assert twin.Plant(control_period_s=2e-3).nstep == 2


def test_copying_data_copies_the_plant(plant):
    import copy

    plant.reset_levitating(0.007)
    clone = copy.copy(plant.data)
    assert clone.act[plant._act] == plant.current_A
    assert clone.qpos[plant._qpos] == plant.gap_m


def test_reset_levitating_rejects_gaps_outside_the_travel(plant):
    for gap in (0.0, -0.001, 0.015):
        with pytest.raises(ValueError, match="gap_m"):
            plant.reset_levitating(gap)
