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
    cols = {name: np.full(n, np.nan) for name in TRACE_COLUMNS}
    time_s, ref_col, gap_col, meas_col, vel_col, cur_col, cmd_col, volt_col = (cols[c] for c in TRACE_COLUMNS)

    reference = np.asarray(reference_m, dtype=float).tolist()
    d_y = None if output_disturbance_m is None else np.asarray(output_disturbance_m, float).tolist()
    d_u = None if input_disturbance_A is None else np.asarray(input_disturbance_A, float).tolist()
    force = None if force_disturbance_N is None else np.asarray(force_disturbance_N, float).tolist()

    delay = DelayLine(command_delay_samples, initial=plant.current_A)
    travel = plant.params.travel_m
    t0 = plant.time_s
    status, message, last_good = PlantStatus.OK, "", {}
    applied_force = 0.0
    k = -1
    for k in range(n):
        gap, current = plant.gap_m, plant.current_A
        t = t0 + k * dt
        y = plant.position_sensor.measure(gap)
        if d_y is not None:
            y += d_y[k]
        i_meas = plant.current_sensor.measure(current)
        ref = reference[k]
        i_cmd = controller.step(t, ref, y)
        i_star = delay.step(i_cmd)
        if d_u is not None:
            i_star += d_u[k]
        voltage = current_loop.step(i_star, i_meas)
        if force is not None and force[k] != applied_force:
            applied_force = force[k]
            plant.apply_force(applied_force)

        time_s[k], ref_col[k], gap_col[k], meas_col[k] = t, ref, gap, y
        vel_col[k], cur_col[k], cmd_col[k], volt_col[k] = plant.velocity_m_s, current, i_cmd, voltage

        if not (math.isfinite(i_cmd) and math.isfinite(voltage)):
            status, message = PlantStatus.DIVERGED, f"non-finite command (I_cmd = {i_cmd}, V = {voltage})"
            last_good = _state(plant)
            break
        last_good = _state(plant)
        plant.step(voltage)
        if not plant.state_finite:
            status, message = PlantStatus.DIVERGED, "non-finite plant state"
            break
        if plant.data.ncon:
            if plant.touching_magnet:
                status, message = PlantStatus.HIT_MAGNET, "the ball struck the magnet face"
                break
            if plant.on_post and ref < travel - DROP_MARGIN_M:
                status, message = PlantStatus.BALL_DROPPED, "the ball is on the post below a levitation reference"
                break
        if on_progress is not None and k % 1000 == 999:
            on_progress(k + 1)
    rows = k + 1
    trace = Trace({name: col[:rows] for name, col in cols.items()})
    t_end = float(time_s[rows - 1]) if rows else t0
    if status is not PlantStatus.OK:
        t_end = plant.time_s if status is not PlantStatus.DIVERGED else t_end
    return trace, Outcome(status, t_end, message, last_good)


def _state(plant: Plant) -> dict[str, float]:
    return {"time_s": plant.time_s, "gap_m": plant.gap_m, "velocity_m_s": plant.velocity_m_s,
            "current_A": plant.current_A}
