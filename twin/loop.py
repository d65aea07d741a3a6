"""The run loop: one control period per tick, the command held, the trace recorded.

Each tick k, at t_k = k·T:

    y[k]     = sensor(x_b(t_k)) + d_y[k]            (ADC, noise, output disturbance)
    I_m[k]   = current sensor(I(t_k))
    I_cmd[k] = controller.step(t_k, r[k], y[k])
    i*[k]    = I_cmd[k − n_d] + d_u[k]              (transport delay n_d, input disturbance)
    V[k]     = current_loop.step(i*[k], I_m[k])
    physics over [t_k, t_k+1) with V[k] held, the external force f[k] applied

The trace row k holds the state at t_k and the signals computed from it.  After each tick
the loop checks the ball; a lost ball ends the run with its status, time and last good state.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from controllers.blocks import DelayLine
from twin.plant import Plant, PlantStatus

#: A ball on the post while the reference is this far above it has been dropped [m].
DROP_MARGIN_M = 1e-3

TRACE_COLUMNS = ("time_s", "ref_m", "gap_m", "gap_meas_m", "velocity_m_s", "current_A",
                 "current_cmd_A", "voltage_V")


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

    status: PlantStatus
    t_end_s: float
    message: str = ""
    last_good_state: dict[str, float] = field(default_factory=dict)


def simulate(plant: Plant, controller, current_loop, reference_m: np.ndarray, *,
             command_delay_samples: int = 0,
             output_disturbance_m: np.ndarray | None = None,
             input_disturbance_A: np.ndarray | None = None,
             force_disturbance_N: np.ndarray | None = None,
             on_progress: Callable[[int], None] | None = None) -> tuple[Trace, Outcome]:
    """Run ``len(reference_m)`` control periods from the plant's current state.

    The controller must share the plant's control period.  The disturbance arrays, when
    given, have one value per tick.  ``on_progress(k)`` is called every 1000 ticks.
    """
    dt = plant.control_period_s
    if abs(controller.dt - dt) > 1e-12 * dt or abs(current_loop.dt - dt) > 1e-12 * dt:
        raise ValueError(f"controller dt {controller.dt!r} s and current loop dt {current_loop.dt!r} s "
                         f"must equal the plant's control period {dt!r} s")
    n = len(reference_m)
    for name, array in (("output_disturbance_m", output_disturbance_m),
                        ("input_disturbance_A", input_disturbance_A),
                        ("force_disturbance_N", force_disturbance_N)):
        if array is not None and len(array) != n:
            raise ValueError(f"{name} has {len(array)} samples; the reference has {n}")
    # preallocated Python lists: a float stored in a list costs a third of one stored in an array
    cols = {name: [math.nan] * n for name in TRACE_COLUMNS}
    time_s, ref_col, gap_col, meas_col, vel_col, cur_col, cmd_col, volt_col = (cols[c] for c in TRACE_COLUMNS)

    reference = np.asarray(reference_m, dtype=float).tolist()
    d_y = None if output_disturbance_m is None else np.asarray(output_disturbance_m, float).tolist()
    d_u = None if input_disturbance_A is None else np.asarray(input_disturbance_A, float).tolist()
    force = None if force_disturbance_N is None else np.asarray(force_disturbance_N, float).tolist()

    delay = DelayLine(command_delay_samples, initial=plant.current_A)
    travel = plant.params.travel_m
    t0 = plant.time_s
    status, message = PlantStatus.OK, ""
    applied_force = 0.0
    # the hot loop: names bound once, MuJoCo arrays read by index, no objects made per tick
    data = plant.data
    qpos, qvel, act = data.qpos, data.qvel, data.act
    i_qpos, i_qvel, i_act = plant.gap_index, plant.velocity_index, plant.current_index
    measure_gap = plant.position_sensor.measure
    measure_current = plant.current_sensor.measure
    controller_step, loop_step, delay_step = controller.step, current_loop.step, delay.step
    model, ctrl, actuator, nstep, saturate = plant.model, plant.data.ctrl, plant.actuator_index, plant.nstep, plant.saturate
    mj_step = mujoco.mj_step
    isfinite = math.isfinite
    last_good = (t0, float(qpos[i_qpos]), float(qvel[i_qvel]), float(act[i_act]))
    k = -1
    for k in range(n):
        gap, velocity, current = float(qpos[i_qpos]), float(qvel[i_qvel]), float(act[i_act])
        t = t0 + k * dt
        if not (isfinite(gap) and isfinite(velocity) and isfinite(current)):
            status, message = PlantStatus.DIVERGED, "non-finite plant state"
            k -= 1  # this sample holds no valid state: the trace ends at the previous one
            break
        y = measure_gap(gap)
        if d_y is not None:
            y += d_y[k]
        i_meas = measure_current(current)
        ref = reference[k]
        i_cmd = controller_step(t, ref, y)
        i_star = delay_step(i_cmd)
        if d_u is not None:
            i_star += d_u[k]
        voltage = loop_step(i_star, i_meas)
        if force is not None and force[k] != applied_force:
            applied_force = force[k]
            plant.apply_force(applied_force)

        time_s[k], ref_col[k], gap_col[k], meas_col[k] = t, ref, gap, y
        vel_col[k], cur_col[k], cmd_col[k], volt_col[k] = velocity, current, i_cmd, voltage
        last_good = (t, gap, velocity, current)

        if not (isfinite(i_cmd) and isfinite(voltage)):
            status, message = PlantStatus.DIVERGED, f"non-finite command (I_cmd = {i_cmd}, V = {voltage})"
            break
        ctrl[actuator] = saturate(voltage)  # Plant.step, inlined
        mj_step(model, data, nstep)
        if data.ncon:
            if plant.touching_magnet:
                status, message = PlantStatus.HIT_MAGNET, "the ball struck the magnet face"
                break
            if plant.on_post and ref < travel - DROP_MARGIN_M:
                status, message = PlantStatus.BALL_DROPPED, "the ball is on the post below a levitation reference"
                break
        if on_progress is not None and k % 1000 == 999:
            on_progress(k + 1)
    rows = k + 1
    trace = Trace({name: np.array(col[:rows]) for name, col in cols.items()})
    t_end = float(time_s[rows - 1]) if rows else t0
    if status in (PlantStatus.HIT_MAGNET, PlantStatus.BALL_DROPPED):
        t_end = plant.time_s  # the contact was found at the end of the last period
    state = dict(zip(("time_s", "gap_m", "velocity_m_s", "current_A"), last_good))
    return trace, Outcome(status, t_end, message, state)
