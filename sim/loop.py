"""The run loop: one control period per tick, the command held, the trace recorded.

Each tick k, at t_k = k·T:

    y[k]     = sensor(x_b(t_k)) + d_y[k]            (ADC, noise, gain, offset, output disturbance; faults)
    I_m[k]   = current sensor(I(t_k))
    I_cmd[k] = controller.step(t_k, r[k], y[k])     (+ I_m[k], V[k − 1] if it measures_current)
    i*[k]    = I_cmd[k − n_d] + d_u[k]              (transport delay n_d, input disturbance)
    V[k]     = current_loop.step(i*[k], I_m[k])     (then amplifier and coil faults)
    physics over [t_k, t_k+1) with V[k] held, the external force f[k] applied

The trace row k holds the state at t_k and the signals computed from it.  At the start of
each tick the loop checks the ball's state, as ``Plant.touching_magnet`` and
``Plant.on_post`` define it (from the gap itself), by the rules of ``sim.status``:

    x_b ≤ 0                        → hit_magnet
    on the post, r < T_b − 1 mm    → ball_dropped, if the ball had been airborne, or if it
                                     has not lifted off within 1 s of the reference leaving
    non-finite state or voltage    → diverged
    MuJoCo reset the state         → diverged, at t_k+1 (the physics of tick k failed)

The controller failing ends the run too, with ``controller_error`` and the error (its type,
message and traceback) in the outcome, by ``sim.failure``'s rules: anything but
KeyboardInterrupt or SystemExit raised by ``step``, a command that is not a finite real
number, or one step taking longer than ``controller_time_limit_s`` (far beyond any control
period: a controller that slow could never run on the rig); a step that never returns is
stopped by ``controllers.watchdog`` within 1.25 times that limit.  A command outside
0–3 A is not a failure: the current loop clamps it, and the run counts those samples.

A lost ball or a failed controller ends the run: the trace stops at the last good sample,
``t_end_s`` is the time the loss was seen, and the outcome carries the last good state.
"""

from __future__ import annotations

import math
import time
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from maglev.controllers.base import measures_current
from maglev.controllers.blocks import DelayLine
from maglev.controllers.watchdog import DEFAULT_LIMIT_S, StepWatchdog
from maglev.sim.failure import as_command, passes, raised, returned
from maglev.sim.status import BallMonitor, RunStatus, check_command, reset_loss
from maglev.twin.faults import Faults
from maglev.twin.plant import STATE_RESET_WARNINGS, Plant, state_reset

INF = math.inf

#: One controller step longer than this is a failed controller [s] (``controllers.watchdog``).
CONTROLLER_TIME_LIMIT_S = DEFAULT_LIMIT_S

#: What ``on_progress`` returns to end a run early (a stop request, a lost remote controller).
STOP = object()


def start_at_rest(plant: Plant, current_loop, initial: str, gap_m: float, seed: int | None = None) -> None:
    """Put the plant and its current loop at the start of a run (the runner's and the
    environment's one episode start):

        post        ball on the post (x_b = T_b), coil off; the current loop at 0 V
        levitating  ball at rest at ``gap_m`` in equilibrium, I = I_c0(x_b0); the current loop
                    holding V = (R_c + R_s)·I, the voltage that holds the true plant there

    ``seed`` reseeds the sensor's noise (None: it goes on); ``current_loop`` may be None (the
    command is the amplifier's voltage).
    """
    if initial == "post":
        plant.reset_on_post(seed=seed)
    else:
        plant.reset_levitating(gap_m, seed=seed)
    if current_loop is not None:
        current_loop.reset(0.0 if initial == "post" else plant.params.resistance_ohm * plant.current_A)


TRACE_COLUMNS = (
    "time_s",
    "ref_m",
    "gap_m",
    "gap_meas_m",
    "velocity_m_s",
    "current_A",
    "current_meas_A",
    "current_cmd_A",
    "voltage_V",
)


@dataclass
class Trace:
    """Columns of one run, one row per control sample (SI units, see ``TRACE_COLUMNS``)."""

    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns["time_s"])


@dataclass(frozen=True)
class Outcome:
    """How the run ended.  ``t_end_s`` is the time of the last recorded sample."""

    status: RunStatus
    t_end_s: float
    message: str = ""
    last_good_state: dict[str, float] = field(default_factory=dict)
    error: dict[str, str] | None = None  # the controller's failure: type, message, traceback


def simulate(
    plant: Plant,
    controller,
    current_loop,
    reference_m: np.ndarray,
    *,
    command_delay_samples: int = 0,
    output_disturbance_m: np.ndarray | None = None,
    input_disturbance_A: np.ndarray | None = None,
    force_disturbance_N: np.ndarray | None = None,
    faults: Faults | None = None,
    on_progress: Callable[[int], object] | None = None,
    progress_every: int = 1000,
    controller_time_limit_s: float = CONTROLLER_TIME_LIMIT_S,
) -> tuple[Trace, Outcome]:
    """Run ``len(reference_m)`` control periods from the plant's current state.

    The controller must share the plant's control period.  The disturbance arrays and the
    fault schedules, when given, have one value per tick.  ``on_progress(k)`` is called
    after every ``progress_every`` ticks, with the plant at the state of tick k; if it returns
    :data:`STOP`, the run ends there (status ok, the trace holds ticks 0 … k − 1).
    """
    dt = plant.control_period_s
    if abs(controller.dt - dt) > 1e-12 * dt or abs(current_loop.dt - dt) > 1e-12 * dt:
        raise ValueError(
            f"controller dt {controller.dt!r} s and current loop dt {current_loop.dt!r} s "
            f"must equal the plant's control period {dt!r} s"
        )
    n = len(reference_m)
    for name, values in (
        ("output_disturbance_m", output_disturbance_m),
        ("input_disturbance_A", input_disturbance_A),
        ("force_disturbance_N", force_disturbance_N),
    ):
        if values is not None and len(values) != n:
            raise ValueError(f"{name} has {len(values)} samples; the reference has {n}")
    if faults is not None:
        faults.check_length(n)
    # preallocated arrays of doubles: 8 bytes a sample (a list would take 32), stored at C speed
    cols = {name: array("d", bytes(8 * n)) for name in TRACE_COLUMNS}
    time_s, ref_col, gap_col, meas_col, vel_col, cur_col, imeas_col, cmd_col, volt_col = (
        cols[c] for c in TRACE_COLUMNS
    )

    reference = np.asarray(reference_m, dtype=float).tolist()
    d_y = None if output_disturbance_m is None else np.asarray(output_disturbance_m, float).tolist()
    d_u = None if input_disturbance_A is None else np.asarray(input_disturbance_A, float).tolist()
    force = None if force_disturbance_N is None else np.asarray(force_disturbance_N, float).tolist()

    delay = DelayLine(command_delay_samples, initial=plant.current_A)
    t0 = plant.time_s
    status, message = RunStatus.OK, ""
    applied_force = 0.0
    # the hot loop: names bound once, MuJoCo arrays read by index, no objects made per tick
    data = plant.data
    qpos, qvel, act = data.qpos, data.qvel, data.act
    i_qpos, i_qvel, i_act = plant.gap_index, plant.velocity_index, plant.current_index
    measure_gap = plant.position_sensor.measure
    measure_current = plant.current_sensor.measure
    controller_step, loop_step, delay_step = controller.step, current_loop.step, delay.step
    measuring = measures_current(controller)  # controllers.base: it reads I_m[k] and V[k − 1] too
    model, ctrl, actuator, nstep, saturate = (
        plant.model,
        plant.data.ctrl,
        plant.actuator_index,
        plant.nstep,
        plant.saturate,
    )
    gate = plant.contact_gate.update
    mj_step = mujoco.mj_step
    isfinite, perf_counter = math.isfinite, time.perf_counter
    check_state = BallMonitor(plant).check
    watchdog = StepWatchdog(controller_time_limit_s)
    error = None
    last_good = (t0, float(qpos[i_qpos]), float(qvel[i_qvel]), float(act[i_act]))
    f = faults.as_lists() if faults is not None else {}
    spike, override, hold, lost = (
        f.get("spike_m"),
        f.get("measurement_override_m"),
        f.get("hold_measurement"),
        f.get("sample_lost"),
    )
    vlimit, extra_r, mass = f.get("voltage_limit_V"), f.get("extra_resistance_ohm"), f.get("mass_kg")
    any_fault = faults is not None
    body_mass, ball = plant.model.body_mass, plant.ball_index
    last_y, last_voltage = float(qpos[i_qpos]), float(plant.data.ctrl[plant.actuator_index])
    t_lost = None
    state_reset(data)  # twin.plant: counters cleared, so that a reset within the run is seen
    # the reset warnings' counters, read as plain ints (a memoryview: a NumPy scalar a read is 3× slower)
    resets, (bad_q, bad_v, bad_a) = memoryview(data.warning.number), STATE_RESET_WARNINGS
    k = -1
    started = watchdog.started  # controllers.watchdog: each step's start, inf between steps
    i_cmd: float
    with watchdog:
        for k in range(n):
            gap, velocity, current = float(qpos[i_qpos]), float(qvel[i_qvel]), float(act[i_act])
            t = t0 + k * dt
            ref = reference[k]
            loss = check_state(t, ref, gap, velocity, current)  # sim.status: the lost-ball rules
            if loss is not None:
                status, message = loss
                t_lost = t
                k -= 1  # the trace ends at the last good sample
                break
            y = measure_gap(gap)
            if d_y is not None:
                y += d_y[k]
            if any_fault:
                if spike is not None:
                    y += spike[k]
                if override is not None and override[k] == override[k]:
                    y = override[k]
                if hold is not None and hold[k]:
                    y = last_y
            last_y = y
            i_meas = measure_current(current)
            try:
                started[0] = asked = perf_counter()
                value = controller_step(t, ref, y, i_meas, last_voltage) if measuring else controller_step(t, ref, y)
                took = perf_counter() - asked
                started[0] = INF
            except BaseException as failure:  # the controller's failure ends its run, not the program
                started[0] = INF
                if passes(failure, watchdog):
                    raise
                message, error = raised(failure, controller_time_limit_s)  # sim.failure
                status = RunStatus.CONTROLLER_ERROR
            else:
                command = value if type(value) is float else as_command(value)
                if command is None or not isfinite(command) or took > controller_time_limit_s:
                    bad = returned(value, command, took, controller_time_limit_s)
                    if bad is not None:
                        status, (message, error) = RunStatus.CONTROLLER_ERROR, bad
                i_cmd = command  # type: ignore[assignment]  # a float unless the run ended just now
            if not status.ok:
                t_lost = t
                k -= 1
                break
            i_star = delay_step(i_cmd)
            if d_u is not None:
                i_star += d_u[k]
            voltage = loop_step(i_star, i_meas)
            if force is not None and force[k] != applied_force:
                applied_force = force[k]
                plant.apply_force(applied_force)

            time_s[k], ref_col[k], gap_col[k], meas_col[k] = t, ref, gap, y
            vel_col[k], cur_col[k], imeas_col[k], cmd_col[k] = velocity, current, i_meas, i_cmd

            coil_voltage = voltage
            if any_fault:
                if lost is not None and lost[k]:
                    voltage = last_voltage
                if vlimit is not None:
                    voltage = min(max(voltage, -vlimit[k]), vlimit[k])
                coil_voltage = voltage if extra_r is None else voltage - extra_r[k] * current
                if mass is not None and mass[k] != body_mass[ball]:
                    body_mass[ball] = mass[k]
            volt_col[k] = voltage
            last_voltage = voltage

            loss = check_command(i_cmd, voltage)
            if loss is not None:
                status, message = loss
                t_lost = t
                k -= 1
                break
            last_good = (t, gap, velocity, current)
            ctrl[actuator] = saturate(coil_voltage)  # Plant.step, inlined
            gate(gap, velocity, current)
            mj_step(model, data, nstep)
            if resets[bad_q] or resets[bad_v] or resets[bad_a]:  # MuJoCo reset the state: lost at t_k+1
                status, message = reset_loss(state_reset(data))  # type: ignore[arg-type]
                t_lost = t0 + (k + 1) * dt
                break
            if on_progress is not None and k % progress_every == progress_every - 1 and on_progress(k + 1) is STOP:
                break  # the caller ends the run: tick k is complete and recorded
    rows = k + 1
    columns = {name: np.frombuffer(col, dtype=float, count=rows).copy() for name, col in cols.items()}
    if faults is not None and faults.flags is not None:
        columns["fault"] = np.asarray(faults.flags[:rows], dtype=float)
    trace = Trace(columns)
    t_end = t_lost if t_lost is not None else (float(time_s[rows - 1]) if rows else t0)
    state = dict(zip(("time_s", "gap_m", "velocity_m_s", "current_A"), last_good))
    return trace, Outcome(status, t_end, message, state, error)
