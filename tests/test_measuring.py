"""A controller that asks for what the rig measures: the coil current and the last voltage."""

import sys
from pathlib import Path

import numpy as np
import pytest

from maglev.controllers.base import measures_current
from maglev.controllers.linear import BadLinearModel, controller_system
from maglev.sim.analysis import analyze, identifications
from maglev.sim.batch import simulate_batch
from maglev.sim.build import build_controller
from maglev.sim.config import RunConfig
from maglev.sim.runner import prepare, run

sys.path.insert(0, str(Path(__file__).parent))

RECORDING = "controllers_for_tests:Recording"


def test_a_run_passes_the_measured_current_and_the_last_voltage():
    prepared = prepare(RunConfig(controller=RECORDING, reference="servo", duration_s=0.3, initial="levitating"))
    voltage_before = float(prepared.plant.data.ctrl[prepared.plant.actuator_index])
    result = run(prepared, progress=False)
    seen = np.array(prepared.controller.seen)
    trace = result.trace
    assert len(seen) == len(trace) and result.outcome.status.ok
    np.testing.assert_array_equal(seen[:, 1], trace["gap_meas_m"])
    np.testing.assert_array_equal(seen[:, 2], trace["current_meas_A"])  # I_m[k], the current loop's own reading
    np.testing.assert_array_equal(seen[1:, 3], trace["voltage_V"][:-1])  # V[k − 1]
    assert seen[0, 3] == voltage_before  # at k = 0: the voltage that held the ball before the run


def test_a_three_argument_controller_is_not_asked():
    assert not measures_current(build_controller(RunConfig(controller="lqr")))
    assert measures_current(build_controller(RunConfig(controller="mpc")))
    assert not measures_current(type("Odd", (), {"measures_current": "yes"})())  # only True declares it


def test_a_batch_runs_measuring_members_one_by_one_with_the_same_rows():
    configs = [RunConfig(controller=RECORDING, duration_s=0.2, seed=s) for s in (1, 2)]
    batched = simulate_batch(configs)
    for config, member in zip(configs, batched):
        alone = run(config, progress=False)
        for name in ("gap_m", "current_cmd_A", "voltage_V"):
            np.testing.assert_array_equal(member.trace[name], alone.trace[name])


def test_the_identified_loop_feeds_the_current_and_matches_the_mpc_s_own_model():
    """The MPC's loop identified through its five-argument step on the linear chain (the current
    and the voltage read from the chain's outputs) against its ``linear_system()`` (r, y, i_meas)."""
    exact = analyze(RunConfig(controller="mpc"))
    with identifications(samples=2**12):  # its slowest mode is ~20 rad/s: 4 s decay it 80 e-folds
        found = analyze(RunConfig(controller="controllers_for_tests:opaque_mpc"))
    assert exact.method == "linear_system" and found.method == "identified"
    assert exact.internally_stable and found.internally_stable
    assert found.delay_margin_ms == pytest.approx(exact.delay_margin_ms, rel=0.02)
    assert found.phase_margin_deg == pytest.approx(exact.phase_margin_deg, abs=0.5)
    assert found.r_ud_peak_db == pytest.approx(exact.r_ud_peak_db, abs=0.2)


def test_a_measuring_controller_s_linear_model_must_read_the_current():
    controller = build_controller(RunConfig(controller="mpc"))
    two_inputs = controller_system(build_controller(RunConfig(controller="lqr")))
    controller.linear_system = lambda: two_inputs
    with pytest.raises(BadLinearModel, match=r"must map \(r, y, i_meas\) to u: it has 2 inputs"):
        controller_system(controller)
