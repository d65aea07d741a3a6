"""The electromagnet plugin against the pure-Python reference, and its config validation."""

import mujoco
import numpy as np
import pytest

from maglev import twin
from maglev.twin import reference
from maglev.twin.params import PLUGIN_KEYS, plugin_config


@pytest.mark.parametrize("gap_mm", [0.1, 0.5, 3.0, 6.0, 9.0, 14.0])
@pytest.mark.parametrize("current_A", [0.0, 0.3, 0.8576, 2.9])
@pytest.mark.parametrize("voltage_V", [-24.0, 0.0, 9.43, 24.0])
def test_force_and_current_derivative_match_reference(plant, gap_mm, current_A, voltage_V):
    p = plant.params
    data = plant.data
    data.qpos[plant._qpos] = gap_mm * 1e-3
    data.act[plant._act] = current_A
    data.ctrl[plant._actuator] = voltage_V
    mujoco.mj_forward(plant.model, data)
    force = reference.magnetic_force_N(current_A, gap_mm * 1e-3, p.km, p.min_gap_m)
    di_dt = reference.current_derivative_A_s(voltage_V, current_A, p.inductance_H, p.resistance_ohm)
    assert plant.force_N == pytest.approx(force, rel=1e-12, abs=1e-300)
    assert data.act_dot[plant._act] == pytest.approx(di_dt, rel=1e-12, abs=1e-300)


def test_ctrl_beyond_the_rail_is_clamped(plant):
    plant.data.ctrl[plant._actuator] = 100.0
    mujoco.mj_forward(plant.model, plant.data)
    p = plant.params
    assert plant.data.act_dot[plant._act] == pytest.approx(p.voltage_limit_V / p.inductance_H)


def test_force_is_finite_at_and_past_the_magnet_face(plant):
    for gap_m in (0.0, -1e-3):
        plant.data.qpos[plant._qpos] = gap_m
        plant.data.act[plant._act] = 3.0
        mujoco.mj_forward(plant.model, plant.data)
        p = plant.params
        assert np.isfinite(plant.force_N)
        assert plant.force_N == pytest.approx(p.km * 9 / (2 * p.min_gap_m**2), rel=1e-12)


def test_python_reads_back_the_config_the_plugin_uses():
    model = twin.load_model(km=7.1e-5, inductance_H=0.5)
    config = plugin_config(model)
    assert set(config) == set(PLUGIN_KEYS.values())
    assert config["Km"] == 7.1e-5 and config["L"] == 0.5
    data = mujoco.MjData(model)
    data.qpos[0], data.act[0] = 0.006, 1.0
    mujoco.mj_forward(model, data)
    assert -data.actuator_force[0] == pytest.approx(7.1e-5 / (2 * 0.006**2), rel=1e-12)


def _xml_with(old: str, new: str) -> str:
    text = twin.MODEL_PATH.read_text()
    assert old in text
    return text.replace(old, new)


@pytest.mark.parametrize(
    "old, new, attribute",
    [
        ('<config key="Km" value="6.5308e-5"/>', '<config key="Km" value="-1"/>', "Km"),
        ('<config key="Km" value="6.5308e-5"/>', '<config key="Km" value="0"/>', "Km"),
        ('<config key="L" value="0.4125"/>', '<config key="L" value="0"/>', "L"),
        ('<config key="L" value="0.4125"/>', "", "L"),
        ('<config key="Rc" value="10"/>', '<config key="Rc" value="-10"/>', "Rc"),
        ('<config key="Rs" value="1"/>', '<config key="Rs" value="one"/>', "Rs"),
        ('<config key="min_gap" value="0.0005"/>', "", "min_gap"),
    ],
)
def test_bad_config_fails_the_load_naming_the_attribute(old, new, attribute):
    with pytest.raises(ValueError, match=f"'{attribute}'"):
        mujoco.MjModel.from_xml_string(_xml_with(old, new))


def test_actuator_without_its_activation_fails_the_load():
    with pytest.raises(ValueError, match="actdim"):
        mujoco.MjModel.from_xml_string(_xml_with('actdim="1"', 'actdim="0"'))
