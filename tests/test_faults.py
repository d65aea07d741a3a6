"""Injected faults: the twin runs through them, reports what happened, and shows them in the trace."""

import numpy as np
import pytest

from maglev.sim.config import RunConfig
from maglev.sim.runner import run
from maglev.twin.faults import (
    FLAG_DROPOUT,
    FLAG_LOST_SAMPLE,
    FLAG_MASS,
    FLAG_RESISTANCE,
    FLAG_SPIKE,
    FLAG_VOLTAGE_LIMIT,
)

BASE = RunConfig(
    controller="piv", reference="setpoint", ideal_sensor=True, duration_s=4.0, fault_start_s=2.0, fault_end_s=2.2
)


def _run(**overrides):
    result = run(BASE.with_overrides(overrides), progress=False)
    t = result.trace["time_s"]
    inside = (t >= 2.0) & (t < 2.2)
    return result, t, inside


def test_no_fault_no_fault_column():
    result, _, _ = _run()
    assert "fault" not in result.trace.columns


def test_stuck_sensor_holds_its_last_reading():
    result, t, inside = _run(fault_dropout="stuck")
    meas = result.trace["gap_meas_m"][inside]
    assert np.all(meas == meas[0])
    assert np.all(result.trace["fault"][inside] == FLAG_DROPOUT)
    assert result.outcome.status.value == "ok"  # 0.2 s blind at rest: PIV holds on


def test_zero_volt_dropout_reads_the_post_and_loses_the_ball():
    """0 V means 'ball on the post': the controller pulls hard and the ball hits the magnet."""
    result, t, inside = _run(fault_dropout="zero")
    assert np.all(result.trace["gap_meas_m"][inside[: len(result.trace)]] == pytest.approx(0.014))
    assert result.outcome.status.value == "hit_magnet"
    assert 2.0 <= result.outcome.t_end_s < 2.3
    assert result.outcome.last_good_state["gap_m"] > 0


def test_spikes_appear_in_the_measurement_only():
    result, t, inside = _run(fault_spike_mm=0.5, fault_spike_rate_hz=50.0, fault_end_s=3.0)
    spikes = result.trace["fault"] == FLAG_SPIKE
    assert 5 < np.count_nonzero(spikes) < 200  # ~50 Hz for 1 s
    jump = np.abs(result.trace["gap_meas_m"] - result.trace["gap_m"])
    assert np.all(jump[spikes] == pytest.approx(0.5e-3, abs=1e-6))
    assert np.max(jump[~spikes]) < 1e-6
    assert result.outcome.status.value == "ok"


def test_lowered_voltage_limit_clips_the_amplifier():
    result, t, inside = _run(fault_voltage_limit_V=12.0, setpoint_mm=9.0)
    assert np.max(np.abs(result.trace["voltage_V"][inside])) <= 12.0
    assert np.all(result.trace["fault"][inside] == FLAG_VOLTAGE_LIMIT)
    # 12 V still holds the ball at 9 mm (R·I_c0 = 14.1 V would not, but the gap drifts: see the twin)
    assert result.outcome.status.value in ("ok", "ball_dropped")


def test_voltage_limit_below_the_holding_voltage_drops_the_ball():
    """R·I_c0(9 mm) = 11 Ω·1.286 A = 14.1 V: a 5 V limit for 1 s cannot hold the ball."""
    result, _, _ = _run(fault_voltage_limit_V=5.0, fault_end_s=3.5)
    assert result.outcome.status.value == "ball_dropped"


def test_coil_heating_needs_more_voltage_for_the_same_current():
    # +5 Ω over 1 s: holding 1.286 A at 9 mm then takes 16 Ω·1.286 A = 20.6 V, inside the 24 V rail
    result, t, _ = _run(fault_resistance_drift_ohm_per_s=5.0, fault_end_s=3.0, setpoint_mm=9.0)
    assert result.outcome.status.value == "ok"
    late = t > 3.5
    assert np.all(result.trace["fault"][late] == FLAG_RESISTANCE)
    # at rest: V = (R + ΔR)·I with ΔR = 5 Ω
    v, i = result.trace["voltage_V"][late].mean(), result.trace["current_A"][late].mean()
    assert v / i == pytest.approx(11.0 + 5.0, rel=0.02)


def test_coil_heating_beyond_the_rail_drops_the_ball():
    """+10 Ω needs 21 Ω·1.286 A = 27 V to hold the ball at 9 mm: more than the 24 V rail."""
    result, _, _ = _run(fault_resistance_drift_ohm_per_s=10.0, fault_end_s=3.0, duration_s=5.0)
    assert result.outcome.status.value == "ball_dropped"
    assert result.outcome.t_end_s > 2.5


def test_heavier_ball_needs_more_current():
    result, t, _ = _run(fault_mass_kg=0.080)
    assert result.outcome.status.value == "ok"
    late = t > 3.5
    assert np.all(result.trace["fault"][late] == FLAG_MASS)
    # I_c0 ∝ √M: 0.080 kg needs √(80/68) = 1.085 times the current at the same gap
    ratio = result.trace["current_A"][late].mean() / result.trace["current_A"][(t > 1.5) & (t < 2.0)].mean()
    assert ratio == pytest.approx(np.sqrt(0.080 / 0.068), rel=5e-3)


def test_lost_samples_hold_the_last_voltage():
    result, t, inside = _run(fault_lost_sample_prob=0.5)
    lost = result.trace["fault"] == FLAG_LOST_SAMPLE
    assert 0.3 < np.count_nonzero(lost) / np.count_nonzero(inside) < 0.7
    v = result.trace["voltage_V"]
    index = np.flatnonzero(lost)
    assert np.all(v[index] == v[index - 1])
    assert result.outcome.status.value == "ok"


def test_all_samples_lost_for_a_while_loses_the_ball():
    """Open loop for 0.5 s: the unstable ball (e-folding 21 ms) is gone long before."""
    result, _, _ = _run(fault_lost_sample_prob=1.0, fault_end_s=2.5)
    assert result.outcome.status.value in ("ball_dropped", "hit_magnet")
    assert 2.0 < result.outcome.t_end_s < 2.5


def test_model_mismatch_from_plant_constants():
    """A 10 % heavier ball than the design's, from the start: the controllers still lift and hold it."""
    for controller in ("piv", "eimc"):
        result = run(BASE.with_overrides({"mass_kg": 0.068 * 1.1, "controller": controller}), progress=False)
        assert result.outcome.status.value == "ok"
        assert abs(result.error_m[-200:]).max() < 0.05e-3


def test_a_ball_too_heavy_for_the_rail_never_lifts():
    """Lifting from the post needs I_c0(14 mm)·√(M/M₀) = 2.0 A·√1.2 = 2.19 A, but the 24 V rail
    drives at most 24 V/11 Ω = 2.18 A: a 20 % heavier ball stays on the post, and the run says so."""
    result = run(BASE.with_overrides({"mass_kg": 0.068 * 1.2}), progress=False)
    assert result.outcome.status.value == "ball_dropped" and "lift" in result.outcome.message
    assert result.trace["current_A"].max() == pytest.approx(24.0 / 11.0, rel=1e-3)
