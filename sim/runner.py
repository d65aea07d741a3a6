"""Run one configuration on the twin: build the plant and the controller, simulate, keep the result."""

from __future__ import annotations

import contextlib
import functools
import math
import time
from dataclasses import dataclass
from typing import SupportsFloat

import numpy as np

from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A
from maglev.sim.build import DesignPlant, build_controller, run_design_plant
from maglev.sim.config import RunConfig
from maglev.sim.errors import in_users_code
from maglev.sim.loop import Outcome, Trace, simulate, start_at_rest
from maglev.sim.references import join_time_s, servo_pattern_mm, slew_limited, square_wave_mm
from maglev.twin.contact import ContactGate
from maglev.twin.faults import (
    FLAG_DROPOUT,
    FLAG_LOST_SAMPLE,
    FLAG_MASS,
    FLAG_RESISTANCE,
    FLAG_SPIKE,
    FLAG_VOLTAGE_LIMIT,
    Faults,
)
from maglev.twin.model import load_model
from maglev.twin.plant import Plant
from maglev.twin.quantities import select
from maglev.twin.sensor import SensorParams
from maglev.twin.warnings import captured_warnings


@dataclass
class RunResult:
    """A finished run: its settings, trace (SI), outcome and timing."""

    config: RunConfig
    trace: Trace
    outcome: Outcome
    wall_time_s: float
    voltage_limit_V: float
    target_m: np.ndarray  # the unlimited reference (eq. 37's pattern, or the set-point)
    controller_label: str = ""
    mujoco_warnings: int = 0  # how many warnings MuJoCo raised during the run (twin.warnings)
    mujoco_warning: str = ""  # the first one's text

    @property
    def dt(self) -> float:
        return 1 / self.config.rate_hz

    @property
    def error_m(self) -> np.ndarray:
        """e = r − x_b, the tracking error on the true gap [m]."""
        return self.trace["ref_m"] - self.trace["gap_m"]

    @property
    def join_time_s(self) -> float:
        """When the slew-limited reference first meets its target."""
        n = len(self.trace)
        return join_time_s(self.trace["ref_m"], self.target_m[:n], self.trace["time_s"])

    @property
    def realtime_factor(self) -> float:
        simulated = len(self.trace) * self.dt
        return simulated / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def summary(self) -> dict:
        o = self.outcome
        low, high = CURRENT_COMMAND_LIMITS_A
        command = self.trace["current_cmd_A"]
        out = {
            "controller": self.config.controller,
            "controller_label": self.controller_label,
            "status": o.status.value,
            "t_end_s": o.t_end_s,
            "message": o.message,
            "last_good_state": o.last_good_state,
            "wall_time_s": self.wall_time_s,
            "realtime_factor": self.realtime_factor,
            "clamped_command_samples": int(np.count_nonzero((command < low) | (command > high))),
            "mujoco_warnings": self.mujoco_warnings,
        }
        if self.mujoco_warnings:
            out["mujoco_warning"] = self.mujoco_warning
        return out | ({"error": o.error} if o.error else {})


def finite_or_none(value: SupportsFloat) -> float | None:
    """JSON has no inf or NaN: an undefined number is None."""
    value = float(value)
    return value if math.isfinite(value) else None


def time_grid_s(config: RunConfig) -> np.ndarray:
    """t_k = k/f_s [s], k = 0 … samples − 1: the control grid."""
    return _grid_s(config.samples, config.rate_hz)


def _grid_s(samples: int, rate_hz: float) -> np.ndarray:
    return np.arange(samples) / rate_hz


def reference_m(config: RunConfig, travel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(slew-limited reference, its target) on the control grid [m], read-only.

    Runs that differ only in the plant (a sweep's points) share one pair: the slew limiter
    is a recursion over the samples, 20 ms for a 20 s run at 1 kHz."""
    c = config
    square = (c.square_amplitude_mm, c.square_period_s) if c.reference == "square" else None
    slew = c.slew_mm_s if c.slew_limit else None
    return _reference_m(c.reference, c.samples, c.rate_hz, c.setpoint_mm, square, c.initial == "post", travel_m, slew)


@functools.lru_cache(maxsize=16)
def _reference_m(
    kind: str,
    samples: int,
    rate_hz: float,
    setpoint_mm: float,
    square: tuple[float, float] | None,
    from_post: bool,
    travel_m: float,
    slew_mm_s: float | None,
) -> tuple[np.ndarray, np.ndarray]:
    """``reference_m`` of the settings it reads (its cache key): the target r*(t_k) of the
    reference kind, and r slew-limited toward it from the post (or from r*(0))."""
    t = _grid_s(samples, rate_hz)
    if kind == "servo":
        target = servo_pattern_mm(t, setpoint_mm) * 1e-3
    elif square is not None:
        target = square_wave_mm(t, setpoint_mm, *square) * 1e-3
    else:
        target = np.full(t.size, setpoint_mm * 1e-3)
    start = travel_m if from_post else target[0]
    max_step = slew_mm_s * 1e-3 / rate_hz if slew_mm_s is not None else math.inf
    reference = slew_limited(target, start, max_step)
    reference.flags.writeable = target.flags.writeable = False
    return reference, target


def disturbances(config: RunConfig) -> dict[str, np.ndarray]:
    """The disturbance arrays ``simulate`` takes, for the configured kind and window."""
    if config.disturbance == "none":
        return {}
    t = time_grid_s(config)
    pulse = ((t >= config.disturbance_start_s) & (t < config.disturbance_end_s)).astype(float)
    kind, size = {
        "output": ("output_disturbance_m", config.disturbance_output_mm * 1e-3),
        "force": ("force_disturbance_N", config.disturbance_force_N),
        "input": ("input_disturbance_A", config.disturbance_input_A),
    }[config.disturbance]
    return {kind: size * pulse}


def faults(config: RunConfig, plant: Plant) -> Faults | None:
    """The fault schedules ``config`` asks for, on the control grid (None if none)."""
    c = config
    t = time_grid_s(c)
    inside = (t >= c.fault_start_s) & (t < c.fault_end_s)
    rng = np.random.default_rng([c.seed, 1])  # a stream of its own: faults never shift the sensor noise
    out = Faults()
    flags = np.zeros(t.size, dtype=int)
    if c.fault_spike_mm > 0:
        hits = inside & (rng.random(t.size) < c.fault_spike_rate_hz / c.rate_hz)
        out.spike_m = np.where(hits, rng.choice([-1.0, 1.0], t.size) * c.fault_spike_mm * 1e-3, 0.0)
        flags |= np.where(hits, FLAG_SPIKE, 0)
    if c.fault_dropout == "stuck":
        out.hold_measurement = inside
    elif c.fault_dropout == "zero":  # 0 V is the reading with the ball on the post
        out.measurement_override_m = np.where(inside, plant.params.travel_m, np.nan)
    if c.fault_dropout != "none":
        flags |= np.where(inside, FLAG_DROPOUT, 0)
    if c.fault_lost_sample_prob > 0:
        lost = inside & (rng.random(t.size) < c.fault_lost_sample_prob)
        out.sample_lost = lost
        flags |= np.where(lost, FLAG_LOST_SAMPLE, 0)
    if c.fault_voltage_limit_V is not None:
        out.voltage_limit_V = np.where(
            inside, min(c.fault_voltage_limit_V, plant.voltage_limit_V), plant.voltage_limit_V
        )
        flags |= np.where(inside, FLAG_VOLTAGE_LIMIT, 0)
    if c.fault_resistance_drift_ohm_per_s > 0:
        heating_s = np.clip(t, c.fault_start_s, c.fault_end_s) - c.fault_start_s
        out.extra_resistance_ohm = c.fault_resistance_drift_ohm_per_s * heating_s
        flags |= np.where(t >= c.fault_start_s, FLAG_RESISTANCE, 0)
    if c.fault_mass_kg is not None:
        after = t >= c.fault_start_s
        out.mass_kg = np.where(after, c.fault_mass_kg, plant.model.body_mass[plant.ball_index])
        flags |= np.where(after, FLAG_MASS, 0)
    if not flags.any() and all(v is None for k, v in out.__dict__.items() if k != "flags"):
        return None
    out.flags = flags
    return out


@dataclass
class PreparedRun:
    """A run ready to simulate: the plant at its start, the designed controller and current
    loop, and every per-tick schedule.  Preparing designs the controller (once)."""

    config: RunConfig
    plant: Plant
    controller: object
    current_loop: object
    reference_m: np.ndarray
    target_m: np.ndarray
    faults: Faults | None
    disturbances: dict[str, np.ndarray]


def prepare(config: RunConfig) -> PreparedRun:
    """Build ``config``'s plant, controller and schedules, without simulating.

    The plant is ``models/maglev.xml`` with ``config``'s constants written in; the
    controller and the current loop are designed on the nominal model (``sim.build``), so
    those constants are a mismatch, unless ``design_on = "plant"``.  Raises ConfigError for a design that rejects its
    parameters, before anything runs.
    """
    sensor = SensorParams(
        noise_std_m=config.noise_std_mm * 1e-3,
        ideal=config.ideal_sensor,
        **{q.key: config.get(q.name) * q.si_per_unit for q in select(run_setting=True, in_model=False)},
    )
    plant = Plant(
        control_period_s=config.dt, model=load_model(**config.plant_overrides()), sensor=sensor, seed=config.seed
    )
    if config.design_on == "plant":
        design = DesignPlant(plant.params, config.dt, config.delay_ms * 1e-3, plant.model, config.setpoint_mm * 1e-3)
    else:
        design = run_design_plant(config)
    controller = build_controller(config, design)
    schedules, pushes = faults(config, plant), disturbances(config)
    plant.contact_gate = ContactGate(
        plant.model,
        plant.params,
        config.dt,
        mass_kg=_lightest_ball(config, plant),
        external_force_N=float(np.max(np.abs(pushes.get("force_disturbance_N", 0.0)))),
        enabled=config.contact_gating,
    )
    current_loop = design.current_loop()
    reference, target = reference_m(config, plant.params.travel_m)
    start_at_rest(plant, current_loop, config.initial, float(reference[0]))
    with in_users_code(f"controller {config.controller!r}: its reset()"):
        controller.reset(plant.gap_m)
    return PreparedRun(config, plant, controller, current_loop, reference, target, schedules, pushes)


def _lightest_ball(config: RunConfig, plant: Plant) -> float:
    """The smallest mass the ball has during the run [kg] (a mass fault may lighten it)."""
    mass = float(plant.model.body_mass[plant.ball_index])
    return mass if config.fault_mass_kg is None else min(mass, config.fault_mass_kg)


def run(
    config: RunConfig | PreparedRun, progress: bool = True, description: str = "", on_tick=None, tick_every: int = 1000
) -> RunResult:
    """Simulate ``config`` (or a prepared run) on the twin.

    ``on_tick(plant, k)``, when given, is called every ``tick_every`` ticks (a live view, real-time
    pacing); returning ``sim.loop.STOP`` ends the run there.  MuJoCo's warnings are captured
    (``twin.warnings``): the result counts them and keeps the first, none reaches the working
    directory.
    """
    with captured_warnings() as warnings:
        prepared = config if isinstance(config, PreparedRun) else prepare(config)
        result = _simulate(prepared, progress, description, on_tick, tick_every)
    result.mujoco_warnings, result.mujoco_warning = warnings.count, warnings.first
    return result


def _simulate(prepared: PreparedRun, progress: bool, description: str, on_tick, tick_every: int) -> RunResult:
    config, plant = prepared.config, prepared.plant
    with _progress_bar(config.samples, progress and on_tick is None, description) as update:
        callback, every = update, 1000
        if on_tick is not None:
            callback, every = (lambda k: on_tick(plant, k)), tick_every
        start = time.perf_counter()
        trace, outcome = simulate(
            plant,
            prepared.controller,
            prepared.current_loop,
            prepared.reference_m,
            command_delay_samples=config.delay_samples,
            faults=prepared.faults,
            on_progress=callback,
            progress_every=every,
            controller_time_limit_s=config.controller_time_limit_s,
            **prepared.disturbances,
        )
        wall = time.perf_counter() - start
    return RunResult(config, trace, outcome, wall, plant.voltage_limit_V, prepared.target_m, config.controller_label)


@contextlib.contextmanager
def _progress_bar(total: int, enabled: bool, description: str):
    """A tqdm bar on stderr that appears only for runs longer than a second."""
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    with tqdm(
        total=total, desc=description or "simulating", unit="sample", unit_scale=True, delay=1.0, leave=False
    ) as bar:
        done = [0]

        def update(k: int) -> None:
            bar.update(k - done[0])
            done[0] = k

        yield update
