"""Collision detection only where a contact is possible: the same trajectory, bit for bit."""

import sys
from pathlib import Path

import numpy as np
import pytest

from maglev.sim.config import RunConfig
from maglev.sim.runner import run
from maglev.twin.contact import ContactGate
from maglev.twin.plant import Plant

sys.path.insert(0, str(Path(__file__).parent))

CASES = {
    "servo, EIMC": {"duration_s": 6.0},
    "regulatory force pulse, PIV": {
        "controller": "piv",
        "reference": "setpoint",
        "duration_s": 4.0,
        "disturbance": "force",
        "disturbance_force_N": 0.1,
        "disturbance_start_s": 2.0,
        "disturbance_end_s": 2.5,
    },
    "lighter ball and sensor spikes": {
        "controller": "piv",
        "duration_s": 4.0,
        "fault_mass_kg": 0.05,
        "fault_start_s": 2.0,
        "fault_end_s": 3.0,
        "fault_spike_mm": 0.5,
    },
    "ends on the post (IMC)": {
        "controller": "imc",
        "controller_params": {"design_gap_mm": 9.0},
        "reference": "setpoint",
        "initial": "levitating",
        "disturbance": "output",
        "disturbance_output_mm": 0.01,
        "disturbance_start_s": 0.5,
        "disturbance_end_s": 0.6,
        "ideal_sensor": True,
        "duration_s": 3.0,
    },
    "ends on the magnet (3 A)": {
        "controller": "controllers_for_tests:FullCurrent",
        "reference": "setpoint",
        "initial": "levitating",
        "duration_s": 1.0,
    },
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_trajectory_is_bit_identical_with_and_without_the_gate(case):
    config = RunConfig.model_validate(CASES[case] | {"seed": 3})
    gated, plain = run(config, progress=False), run(config.with_overrides({"contact_gating": False}), progress=False)
    assert gated.outcome == plain.outcome
    assert set(gated.trace.columns) == set(plain.trace.columns)
    for column in gated.trace.columns:
        assert np.array_equal(gated.trace[column], plain.trace[column]), column
    expected = {"ends on the post (IMC)": "ball_dropped", "ends on the magnet (3 A)": "hit_magnet"}.get(case, "ok")
    assert gated.outcome.status.value == expected


def test_a_sweep_gives_the_same_rows_with_and_without_the_gate():
    import concurrent.futures

    from maglev.sweep import run_sweep

    points = [{"delay_ms": 0.0}, {"delay_ms": 30.0}]  # the second loses the ball
    rows = {}
    with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
        for gating in (True, False):
            found = run_sweep("servo", {"duration_s": 1.5, "contact_gating": gating}, points, pool, progress=False)
            rows[gating] = [{k: v for k, v in r.items() if k not in ("wall_time_s", "realtime_factor")} for r in found]
    assert rows[True] == rows[False] and rows[True][1]["status"] != "ok"


def test_the_gate_is_off_in_free_flight_and_on_near_either_surface():
    plant = Plant()
    gate = plant.contact_gate
    p = plant.params
    assert not gate.contact_possible(0.009, 0.0, 1.3)  # mid-gap, at rest: no contact possible
    assert gate.contact_possible(1e-5, 0.0, 1.3)  # 10 µm from the magnet
    assert gate.contact_possible(p.travel_m - 1e-6, 0.0, 1.3)  # on the post
    assert gate.contact_possible(0.009, 10.0, 1.3)  # 10 m/s covers 9 mm in a millisecond
    # toward the post the ball falls at most at g: from rest, ½·g·T² = 4.9 µm in a millisecond
    assert gate.contact_possible(p.travel_m - 4e-6, 0.0, 0.0)
    assert not gate.contact_possible(p.travel_m - 6e-6, 0.0, 0.0)


def test_the_bound_covers_the_fastest_approach_the_physics_allows():
    """From any state the gate calls safe, one period of the strongest pull (the rail's current)
    or of free fall does not reach either surface."""
    plant = Plant()
    gate: ContactGate = plant.contact_gate
    rng = np.random.default_rng(0)
    travel = plant.params.travel_m
    checked = 0
    for _ in range(200):
        gap, velocity = rng.uniform(0.0002, travel - 0.0001), rng.uniform(-0.2, 0.2)
        if gate.contact_possible(gap, velocity, 2.2):
            continue
        for voltage in (24.0, -24.0):
            plant.data.qpos[plant.gap_index], plant.data.qvel[plant.velocity_index] = gap, velocity
            plant.data.act[plant.current_index] = 2.2
            plant.contact_gate.enabled = False
            plant.step(voltage)
            assert 0.0 < plant.gap_m < travel
            checked += 1
    assert checked > 100
