"""The plant's ladder (docs/plant.md): each term beyond the ideal law, in the plugin and the sensor.

Each term is checked against its own equation, written here from docs/plant.md (not read from
the plugin): the force law's gap offset and exponent, K_m's saturation, L(x) and its motional
back-EMF, the eddy lag, the coil's drift, the sensor's quadratic term.  Off, each is the ideal
plant bit for bit; on, each reaches the run settings, the batch and the linearisation.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from maglev import twin
from maglev.sim.batch import simulate_batch
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.runner import prepare, run
from maglev.twin.linearize import linearize
from maglev.twin.quantities import select
from maglev.twin.sensor import SensorParams

KM, L0, R, MIN_GAP, G = 6.5308e-5, 0.4125, 11.0, 5e-4, 9.81

#: one setting per term, each well inside its bounds (the run settings' names and units)
TERMS = {
    "force_gap_offset_mm": 0.3,
    "force_exponent": 2.2,
    "km_saturation_per_A2": 0.03,
    "inductance_gap_H": 0.1,
    "eddy_time_constant_ms": 3.0,
    "coil_resistance_drift_ohm_per_s": 0.05,
    "sensor_quadratic_per_mm": 0.002,
}


def _forward(model, gap_m, current_A, voltage_V=0.0, velocity_m_s=0.0, eddy_A=0.0, time_s=0.0):
    data = mujoco.MjData(model)
    data.time = time_s
    data.qpos[0], data.qvel[0], data.act[0], data.ctrl[0] = gap_m, velocity_m_s, current_A, voltage_V
    if model.na == 2:
        data.act[1] = eddy_A
    mujoco.mj_forward(model, data)
    return data


def _open_loop(model, seconds=0.3, start_gap_m=0.009):
    """The ball from rest at 9 mm under a voltage that holds it roughly, with a wobble: (qpos, act) per step."""
    data = mujoco.MjData(model)
    data.qpos[0], data.act[0] = start_gap_m, 1.286
    out = []
    for k in range(int(seconds * 1000)):
        data.ctrl[0] = 14.15 + 3 * math.sin(2 * math.pi * 7 * k / 1000)
        mujoco.mj_step(model, data)
        out.append((data.qpos[0], data.qvel[0], data.act[0]))
    return np.array(out)


def test_every_term_is_a_run_setting_with_its_unit_and_off_by_default():
    config = RunConfig()
    rows = {q.name: q for q in select(ladder=True)}
    assert set(TERMS) <= set(rows)
    for name, q in rows.items():
        assert q.unit and q.run_setting and name in RunConfig.model_fields
        assert getattr(config, name) == q.nominal  # off
        assert q.allows(q.nominal) and q.low < q.high
    assert RunConfig().plant_overrides() == {}  # the model as it stands: nothing written
    with pytest.raises(ConfigError, match="force_exponent"):
        RunConfig().with_overrides({"force_exponent": "9"})


def test_each_term_off_is_the_ideal_plant_bit_for_bit():
    """Every term written at its off value: the same trajectory as the model as it stands, to the bit."""
    off = {q.name: q.nominal for q in select(ladder=True, in_model=True)}
    reference = _open_loop(twin.load_model())
    np.testing.assert_array_equal(_open_loop(twin.load_model(**off)), reference)
    sensor, linear = SensorParams(quadratic_per_m=0.0), SensorParams()
    gaps = np.linspace(0.005, 0.014, 11)
    np.testing.assert_array_equal(sensor.ideal_reading_m(gaps, 0.014), linear.ideal_reading_m(gaps, 0.014))


@pytest.mark.parametrize("gap_mm", [0.2, 3.0, 9.0, 14.0])
@pytest.mark.parametrize("current_A", [0.0, 0.9, 2.5])
def test_the_force_terms_follow_their_law(gap_mm, current_A):
    """F = K_m·I²/((1 + β·I²)·2·x_e²)·(x_r/x_e)^(n − 2), x_e = max(x + x_0, x_min), x_r = 9 mm."""
    x0, n, beta, xr = 3e-4, 2.2, 0.03, 0.009
    model = twin.load_model(force_gap_offset_mm=x0 * 1e3, force_exponent=n, km_saturation_per_A2=beta)
    data = _forward(model, gap_mm * 1e-3, current_A)
    xe = max(gap_mm * 1e-3 + x0, MIN_GAP)
    expected = KM * current_A**2 / ((1 + beta * current_A**2) * 2 * xe**2) * (xr / xe) ** (n - 2)
    assert -data.actuator_force[0] == pytest.approx(expected, rel=1e-12, abs=1e-300)
    assert twin.PlantParams.from_model(model).force_N(current_A, gap_mm * 1e-3) == pytest.approx(expected, rel=1e-12)


def test_the_gap_dependent_inductance_and_its_motional_back_emf():
    """L(x)·dI/dt = V − R·I − I·L'(x)·ẋ, L(x) = L_0 + L_1/(1 + x/a), L'(x) = −(L_1/a)/(1 + x/a)²."""
    l1, a = 0.1, 0.005
    model = twin.load_model(inductance_gap_H=l1, inductance_gap_length_mm=a * 1e3)
    states = [(0.006, 0.0, 1.0, 5.0), (0.009, 0.05, 1.3, 14.0), (0.012, -0.08, 2.0, -3.0)]
    for gap, velocity, current, voltage in states:
        data = _forward(model, gap, current, voltage, velocity)
        inductance = L0 + l1 / (1 + gap / a)
        slope = -(l1 / a) / (1 + gap / a) ** 2
        expected = (voltage - R * current - current * slope * velocity) / inductance
        assert data.act_dot[0] == pytest.approx(expected, rel=1e-12)
    # the motional EMF is the ball's: moving it changes dI/dt by −I·L'(x)·ẋ/L(x), and nothing without L_1
    still, moving = _forward(model, 0.009, 1.3, 14.0, 0.0), _forward(model, 0.009, 1.3, 14.0, 0.05)
    assert moving.act_dot[0] - still.act_dot[0] > 0  # the ball falling away lowers L: the EMF drives I up
    ideal = twin.load_model()
    assert _forward(ideal, 0.009, 1.3, 14.0, 0.05).act_dot[0] == _forward(ideal, 0.009, 1.3, 14.0, 0.0).act_dot[0]


def test_the_eddy_lag_needs_its_second_activation_and_lags_the_force():
    """τ_e·dI_f/dt = I − I_f, I_f = I + e: after a current step the force rises as 1 − e^(−t/τ_e)."""
    tau = 0.003
    model = twin.load_model(eddy_time_constant_ms=tau * 1e3)
    assert model.na == 2 and twin.load_model().na == 1
    data = _forward(model, 0.009, 1.2, 13.2, eddy_A=-0.2)
    assert -data.actuator_force[0] == pytest.approx(KM * 1.0**2 / (2 * 0.009**2), rel=1e-12)  # I_f = 1.0 A
    assert data.act_dot[1] == pytest.approx(0.2 / tau - data.act_dot[0], rel=1e-12)
    # the coil's current stepped from 0 to 1 A and held (V = R·I): I_f rises as 1 − e^(−t/τ_e)
    data = mujoco.MjData(model)
    data.qpos[0], data.act[0], data.act[1], data.ctrl[0] = 0.009, 1.0, -1.0, R * 1.0
    rk4 = (1e-3 / tau) ** 5 / 120  # RK4's local error on e^(−h/τ_e) at h = 1 ms (3.4e-5 at 3 ms)
    for step in range(1, 16):
        mujoco.mj_step(model, data)
        assert data.act[0] == pytest.approx(1.0, abs=1e-12)
        assert data.act[0] + data.act[1] == pytest.approx(1 - math.exp(-step * 1e-3 / tau), abs=1.5 * rk4), step
    with pytest.raises(ValueError, match="actdim"):  # the plugin refuses a lag without its state
        lagged = '<config key="eddy_tau" value="0.003"/><config key="min_gap"'
        mujoco.MjModel.from_xml_string(twin.MODEL_PATH.read_text().replace('<config key="min_gap"', lagged))


def test_the_coil_resistance_drifts_with_time():
    drift = 0.05
    model = twin.load_model(coil_resistance_drift_ohm_per_s=drift)
    data = _forward(model, 0.009, 1.0, 12.0, time_s=20.0)
    assert data.act_dot[0] == pytest.approx((12.0 - (R + drift * 20.0) * 1.0) / L0, rel=1e-12)


def test_the_sensors_quadratic_term_and_its_inverse():
    """V = (u + c·u²)/K_s, u = T_b − x_b − x_o; the reading's inverse returns the gap."""
    c, offset, gain = 2.0, 2e-4, 2.9e-3  # c in 1/m: 0.002 /mm
    params = SensorParams(sensitivity_m_per_V=gain, offset_m=offset, quadratic_per_m=c, noise_std_m=0.0, adc_bits=24)
    gaps = np.linspace(0.004, 0.014, 9)
    u = 0.014 - gaps - offset
    expected = 0.014 - (2.83e-3 / gain) * (u + c * u * u)
    np.testing.assert_allclose(params.ideal_reading_m(gaps, 0.014), expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(params.true_gap_m(expected, 0.014), gaps, rtol=0, atol=1e-15)
    sensor = twin.PositionSensor(params, 0.014)
    np.testing.assert_allclose([sensor.measure(g) for g in gaps], expected, atol=2e-9)  # a 24-bit ADC's count


@pytest.mark.parametrize("term", [t for t in TERMS if t != "sensor_quadratic_per_mm"])
def test_each_force_or_coil_term_holds_the_ball_where_params_says(term):
    """Plant.reset_levitating (PlantParams' holding current, the ladder's own formula) holds the
    ball: no acceleration at rest at 6 mm (off x_r = 9 mm, where K_m holds whatever the exponent)."""
    plant = twin.Plant(model=twin.load_model(**{term: TERMS[term]}))
    plant.reset_levitating(0.006)
    assert abs(plant.data.qacc[plant.velocity_index]) < 1e-9
    if term in ("force_gap_offset_mm", "force_exponent", "km_saturation_per_A2"):
        ideal = twin.PlantParams.from_model(twin.load_model()).equilibrium_current_A(0.006)
        assert plant.current_A != pytest.approx(ideal, rel=1e-3)


def test_every_rung_linearises_to_its_own_formulas():
    """mjd_transitionFD sees the terms: ω_b = √(n·g/x_e) with the offset and exponent, the coil's
    pole −R/L(x_b0) with L(x), a third pole −1/τ_e with the eddy lag."""
    x0, n = 3e-4, 2.2
    lin = linearize(twin.Plant(model=twin.load_model(force_gap_offset_mm=x0 * 1e3, force_exponent=n)), 0.006)
    assert lin.ball_poles_rad_s[1] == pytest.approx(math.sqrt(n * G / (0.006 + x0)), rel=1e-5)
    lin = linearize(twin.Plant(model=twin.load_model(inductance_gap_H=0.1)), 0.006)
    assert lin.coil_pole_rad_s == pytest.approx(-R / (L0 + 0.1 / (1 + 0.006 / 0.005)), rel=1e-4)
    lin = linearize(twin.Plant(model=twin.load_model(eddy_time_constant_ms=3.0)), 0.006)
    poles = np.sort(np.real(np.roots(lin.current_to_gap_den)))
    assert poles == pytest.approx([-1 / 0.003, -57.18, 57.18], rel=2e-3)
    assert lin.gain_m_per_A == pytest.approx(0.0070, rel=1e-2)  # the lag has unit gain


def test_the_chain_a_controller_drives_is_linearised_on_the_rung_asked_for():
    """``maglev linearize --chain --set`` designs on the plant of the settings, not the nominal one:
    its unstable pole is e^{ω_b·T} with ω_b = √(n·g/(x_b0 + x0)), its I_c0 the offset's
    (x_b0 + x0)/x_b0 times the nominal; bad values are refused before anything is built."""
    import maglev

    x0, n, dt = 3e-4, 2.2, 1e-3
    nominal = maglev.linearize(gap_mm=6, chain=True).data
    rung = maglev.linearize(gap_mm=6, chain=True, plant={"force_gap_offset_mm": x0 * 1e3, "force_exponent": n}).data
    unstable = max(complex(*p).real for p in rung["poles_z"])
    assert unstable == pytest.approx(math.exp(math.sqrt(n * G / (0.006 + x0)) * dt), rel=1e-5)
    assert max(complex(*p).real for p in nominal["poles_z"]) == pytest.approx(math.exp(math.sqrt(2 * G / 0.006) * dt))
    shifted = maglev.linearize(gap_mm=6, chain=True, plant={"force_gap_offset_mm": x0 * 1e3}).data
    ratio = shifted["equilibrium_current_A"] / nominal["equilibrium_current_A"]
    assert ratio == pytest.approx((0.006 + x0) / 0.006, rel=1e-9)
    with pytest.raises(ConfigError, match=r"^force_gap_offset_mm = 'x': must be a number$"):
        maglev.linearize(chain=True, plant={"force_gap_offset_mm": "x"})


def test_a_rung_is_a_run_setting_and_reaches_the_batch_bit_for_bit():
    """``--set`` reaches the plugin; a batch of members on different rungs steps each as its own run."""
    base = RunConfig(duration_s=2.5)
    configs = [base.with_overrides({name: value, "seed": k}) for k, (name, value) in enumerate(TERMS.items())]
    # the eddy lag's state moved with the member in and out of its contact periods (its dI/dt sees L(x))
    configs.append(base.with_overrides({"eddy_time_constant_ms": 3.0, "inductance_gap_H": 0.1}))
    singles = [run(c) for c in configs]
    ideal = run(base)
    for single in singles:
        assert single.outcome.status.ok
        assert not np.array_equal(single.trace["gap_m"], ideal.trace["gap_m"])  # the term acts
    prepared = [prepare(c) for c in configs]
    assert prepared[0].plant.params.force_gap_offset_m == pytest.approx(3e-4)
    batched = simulate_batch(prepared)
    for single, member in zip(singles, batched):
        for name, column in single.trace.columns.items():
            np.testing.assert_array_equal(member.trace[name], column, err_msg=name)


def test_maglev_linearize_takes_a_rung_and_refuses_what_is_not_the_plants(capsys):
    import json

    from maglev.cli import main

    assert main(["linearize", "--gap-mm", "6", "--set", "force_exponent=2.2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["ladder"] == {"force_exponent": 2.2}
    assert result["ball_poles_rad_s"][1] == pytest.approx(math.sqrt(2.2 * G / 0.006), rel=1e-5)
    assert all(err < 1e-3 for err in result["relative_error"].values())  # the rung's own formulas
    assert main(["linearize", "--set", "sensor_gain_mm_per_V=3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a constant of the plant" in err
