"""The chain a controller drives, with its states and outputs named and its limits beside it."""

import control
import numpy as np
import pytest

import maglev
from maglev.controllers.linear import delay_system
from maglev.sim.build import design_plant
from maglev.sim.linear import CHAIN_OUTPUTS, chain_voltage_input, closed_loop, plant_chain, plant_system

GAP_M = 0.009


def _blocks(plant, delay_samples):
    """The same chain assembled from the implemented blocks (the delay line, the current loop's
    own linear model, the sampled twin), by python-control's interconnection: another path."""
    lin = plant.linearization(GAP_M)
    dt = plant.dt
    blocks = [
        delay_system(delay_samples, dt, "u", "i_star", "delay"),
        plant.current_loop().linear_system(),
        plant_system(lin.A, lin.B, dt),
    ]
    return control.interconnect(blocks, inplist=["u"], outlist=["y", "i_meas", "V"], inputs=["u"], outputs=3)


@pytest.mark.parametrize("delay_ms", [0.0, 3.0])
def test_the_named_chain_is_the_interconnection_of_the_implemented_blocks(delay_ms):
    plant = design_plant(1000.0, delay_ms * 1e-3)
    named = plant.chain(GAP_M, outputs=("gap_m", "current_A", "voltage_V"))
    omega = np.logspace(-1, np.log10(3000.0), 60)
    ours = named.frequency_response(omega).frdata[:, 0, :]
    theirs = _blocks(plant, plant.command_delay_samples).frequency_response(omega).frdata[:, 0, :]
    np.testing.assert_allclose(ours, theirs, rtol=1e-9)
    assert list(named.output_labels) == ["gap_m", "current_A", "voltage_V"]
    delays = [f"command_delay_{j}_A" for j in range(1, plant.command_delay_samples + 1)]
    assert list(named.state_labels) == delays + ["pi_integral_V", "gap_m", "velocity_m_s", "current_A"]


def test_the_states_are_what_their_names_say():
    """From rest, a command step u: the delay line holds u, the PI's integral moves by K_i·T·u in
    one period, the voltage jumps by K_p·u (its direct term) and the gap starts at zero."""
    plant = design_plant(1000.0, 2e-3)
    chain = plant.chain(GAP_M, outputs=CHAIN_OUTPUTS)
    names, A, B = list(chain.state_labels), np.asarray(chain.A), np.asarray(chain.B)[:, 0]
    u = 0.1
    x1 = B * u
    assert x1[names.index("command_delay_1_A")] == pytest.approx(u) and x1[names.index("pi_integral_V")] == 0
    x3 = A @ (A @ x1 + B * u) + B * u  # u[k − 2] reaches the current loop at k = 2
    design = plant.current_loop().design
    assert x3[names.index("pi_integral_V")] == pytest.approx(design.ki_V_per_A_s * plant.dt * u)
    direct = plant.chain(GAP_M, include_delay=False, outputs=("voltage_V",))
    assert float(np.asarray(direct.D)[0, 0]) == pytest.approx(design.kp_V_per_A)
    assert not np.any(np.asarray(plant.chain(GAP_M).D))  # the gap alone: strictly proper, as before


def test_the_limits_and_the_operating_point():
    plant = design_plant(1000.0)
    limits = plant.chain_limits(GAP_M)
    assert limits.current_command_A == (0.0, 3.0) and limits.voltage_V == (-24.0, 24.0)
    current = plant.linearization(GAP_M).equilibrium_current_A
    assert limits.operating_voltage_V == pytest.approx(plant.params.resistance_ohm * current)
    low, high = limits.voltage_deviation_V
    assert high - low == pytest.approx(48.0) and low < -24.0 < 0 < high < 24.0


def test_a_clipped_voltage_enters_as_the_plant_input():
    """G: the chain with V raised by δ from outside equals the chain's step plus G·δ."""
    plant = design_plant(1000.0, 1e-3)
    lin = plant.linearization(GAP_M)
    G = chain_voltage_input(lin.A, lin.B, plant.dt, plant.command_delay_samples)
    sampled_B = np.asarray(plant_system(lin.A, lin.B, plant.dt).B)[:, 0]
    np.testing.assert_array_equal(G[-3:], sampled_B)
    assert not np.any(G[:-3])  # the delay line and the PI's integral do not see the rail


def test_the_json_names_states_outputs_and_limits():
    result = maglev.linearize(gap_mm=9, chain=True, rate_hz=1000)
    data = result.data
    assert data["outputs"] == list(CHAIN_OUTPUTS)
    assert data["states"] == ["pi_integral_V", "gap_m", "velocity_m_s", "current_A"]
    assert np.shape(data["C"]) == (4, 4) and np.shape(data["D"]) == (4, 1)
    assert data["limits"]["voltage_V"] == [-24.0, 24.0] and data["limits"]["current_command_A"] == [0.0, 3.0]
    assert "pi_integral_V" in result.text and "±24 V" in result.text


def test_bad_outputs_and_a_mismatched_loop_are_refused():
    plant = design_plant(1000.0)
    lin = plant.linearization(GAP_M)
    with pytest.raises(ValueError, match="outputs = \\['speed'\\]"):
        plant_chain(plant.current_loop(), lin.A, lin.B, outputs=("speed",))
    law = control.ss([[0.5]], [[1.0, 1.0, 1.0]], [[1.0]], [[0.0, 0.0, 0.0]], plant.dt)  # reads (r, y, i_meas)
    with pytest.raises(ValueError, match="reads 2 measurements, the chain has 1"):
        closed_loop(law, plant.chain(GAP_M))
