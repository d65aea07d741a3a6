"""Recordings for calibration tests and benchmarks, made by the twin in closed loop.

A rig logs what its DAQ reads: the measured gap (through a sensor with its own gain and
offset, noise and the 12-bit ADC), the measured current (ADC across the sense resistor), the
current command and the voltage sent to the amplifier.  ``twin_recording`` runs the twin as
``maglev.sim.runner.run`` does (``Plant``, ``build_controller``, ``build_current_loop``,
``simulate``), with a perturbed model and sensor, and keeps exactly those readings, plus the
truth for the test to compare with.

The controllers are designed on the nominal model, as on a real rig whose constants have
drifted.  The excitation is the eq. (37) multi-sine, slew-limited from the post.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maglev.outputs import write_csv_atomic
from maglev.sim.build import build_controller, design_plant
from maglev.sim.config import RunConfig
from maglev.sim.fields import nominal_params
from maglev.sim.loop import simulate
from maglev.sim.references import servo_pattern_mm, slew_limited
from maglev.twin.faults import Faults
from maglev.twin.model import load_model
from maglev.twin.plant import Plant
from maglev.twin.sensor import SensorParams

#: The truth a recording was made with: plant constants (``load_model`` names), sensor, delay.
PLANT_KEYS = ("km", "coil_resistance_ohm", "inductance_H", "mass_kg")


@dataclass(frozen=True)
class TwinRecording:
    """The columns a rig logs (``calibrate``'s CSV names and units) and the truth behind them."""

    columns: dict[str, np.ndarray]
    truth: dict[str, float]
    true_gap_m: np.ndarray = field(repr=False)

    def write_csv(self, path: Path) -> Path:
        write_csv_atomic(path, self.columns, fmt="%.10g")
        return Path(path)


class _Drifting:
    """Wraps a position sensor: its offset drifts by ``rate_m_per_tick`` every reading."""

    def __init__(self, sensor, rate_m_per_tick: float):
        self._sensor, self._rate, self._ticks = sensor, rate_m_per_tick, 0

    def measure(self, value: float) -> float:
        reading = self._sensor.measure(value + self._rate * self._ticks)  # the offset adds to x_b
        self._ticks += 1
        return reading


class _ReadingRecorder:
    """Wraps a sensor: ``measure`` returns the wrapped reading and keeps it."""

    def __init__(self, sensor):
        self._sensor = sensor
        self.readings: list[float] = []

    def measure(self, value: float) -> float:
        reading = self._sensor.measure(value)
        self.readings.append(reading)
        return reading


def servo_reference_m(duration_s: float, rate_hz: float, travel_m: float, slew_mm_s: float = 5.0) -> np.ndarray:
    """Eq. (37) about 9 mm, slew-limited from the post [m]."""
    t = np.arange(round(duration_s * rate_hz)) / rate_hz
    return slew_limited(servo_pattern_mm(t) * 1e-3, travel_m, slew_mm_s * 1e-3 / rate_hz)


def twin_recording(
    duration_s: float = 8.0,
    *,
    controller: str = "piv",
    rate_hz: float = 1000.0,
    km_scale: float = 1.0,
    resistance_scale: float = 1.0,
    inductance_scale: float = 1.0,
    mass_kg: float | None = None,
    sensor_gain_scale: float = 1.0,
    sensor_offset_mm: float = 0.0,
    noise_std_mm: float = 0.005,
    delay_samples: int = 0,
    seed: int = 0,
    initial: str = "post",
    stop_s: float = 0.0,
    sensor_offset_drift_mm_per_s: float = 0.0,
) -> TwinRecording:
    """A closed-loop servo run of the twin with perturbed constants, as a rig would log it.

    ``*_scale`` multiply the model's K_m, R_c, L_c and the sensor's gain K_s (the software
    reads it with Quanser's K_r, so a scale ≠ 1 is a gain error); ``delay_samples`` is the
    added transport delay on the current command.  ``initial`` is "post" (Quanser's start:
    the ball on the post, the reference slewing up from it) or "levitating" (in equilibrium at
    the pattern's first value: a coil too hot to lift the ball at 24 V must start there).  The
    last ``stop_s`` the amplifier is off and the reference at the post, so that the ball drops
    and rests on the post (the end of a session).  ``sensor_offset_drift_mm_per_s`` makes the
    sensor's offset drift linearly from ``sensor_offset_mm`` at t = 0 (a warming sensor).
    """
    nominal = nominal_params()
    overrides = {
        "km": nominal.km * km_scale,
        "coil_resistance_ohm": nominal.coil_resistance_ohm * resistance_scale,
        "inductance_H": nominal.inductance_H * inductance_scale,
    }
    if mass_kg is not None:
        overrides["mass_kg"] = mass_kg
    base = SensorParams()
    sensor = SensorParams(
        sensitivity_m_per_V=base.sensitivity_m_per_V * sensor_gain_scale,
        offset_m=sensor_offset_mm * 1e-3,
        noise_std_m=noise_std_mm * 1e-3,
    )
    plant = Plant(control_period_s=1 / rate_hz, model=load_model(**overrides), sensor=sensor, seed=seed)
    position_loop = build_controller(RunConfig(controller=controller, rate_hz=rate_hz))
    current_loop = design_plant(rate_hz).current_loop()
    travel = plant.params.travel_m
    if initial == "post":
        reference = servo_reference_m(duration_s, rate_hz, travel)
        plant.reset_on_post()
        current_loop.reset()
    elif initial == "levitating":
        t = np.arange(round(duration_s * rate_hz)) / rate_hz
        reference = servo_pattern_mm(t) * 1e-3
        # in equilibrium where the (perturbed) sensor reads the first reference, and bumpless:
        # PIV's integral starts at what its feed-forward, designed on the nominal K_m, lacks
        if controller != "piv":
            raise ValueError("a levitating start is bumpless for PIV only")
        ratio = sensor.sensitivity_m_per_V / sensor.readout_m_per_V
        plant.reset_levitating(travel - sensor.offset_m - ratio * (travel - float(reference[0])))
        current_loop.reset(plant.params.resistance_ohm * plant.current_A)
        integral = position_loop.integrator
        integral.initial = min(
            max(plant.current_A - position_loop.design.kff_A_per_m * float(reference[0]), integral.low), integral.high
        )
    else:
        raise ValueError(f"initial = {initial!r}: must be 'post' or 'levitating'")
    position_loop.reset(plant.gap_m)
    faults = None
    if stop_s > 0:
        stopped = np.arange(len(reference)) >= len(reference) - round(stop_s * rate_hz)
        reference = np.where(stopped, travel, reference)
        faults = Faults(voltage_limit_V=np.where(stopped, 0.0, plant.voltage_limit_V))
    position_sensor = plant.position_sensor
    if sensor_offset_drift_mm_per_s:
        position_sensor = _Drifting(position_sensor, sensor_offset_drift_mm_per_s * 1e-3 / rate_hz)
    gap_reader = _ReadingRecorder(position_sensor)
    current_reader = _ReadingRecorder(plant.current_sensor)
    plant.position_sensor, plant.current_sensor = gap_reader, current_reader
    trace, outcome = simulate(
        plant, position_loop, current_loop, reference, command_delay_samples=delay_samples, faults=faults
    )
    if not outcome.status.ok:
        raise RuntimeError(f"the recording run lost the ball: {outcome.status.value} at {outcome.t_end_s:.3f} s")
    n = len(trace)
    columns = {
        "time_s": trace["time_s"],
        "ref_mm": trace["ref_m"] * 1e3,
        "gap_meas_mm": np.asarray(gap_reader.readings[:n]) * 1e3,
        "current_A": np.asarray(current_reader.readings[:n]),
        "current_cmd_A": trace["current_cmd_A"],
        "voltage_V": trace["voltage_V"],
    }
    truth = dict(overrides)
    truth.setdefault("mass_kg", nominal.mass_kg)
    truth |= {
        "sensor_gain_mm_per_V": sensor.sensitivity_m_per_V * 1e3,
        "sensor_offset_mm": sensor_offset_mm,
        "delay_ms": delay_samples * 1e3 / rate_hz,
    }
    return TwinRecording(columns, truth, trace["gap_m"])
