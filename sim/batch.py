"""N runs of one scenario in lock-step: ``sim.loop.simulate``'s tick over a ``twin.batch.BatchPlant``.

Tick k, at t_k = t_0 + k·T, for every member i still running, in ``simulate``'s order:

    status(x_b,i(t_k), r_i[k])           (``sim.status.BallMonitor``, the member's own)
    y_i[k]     = sensor_i(x_b,i(t_k)) + d_y,i[k],     I_m,i[k] = current sensor_i(I_i(t_k))
    I_cmd,i[k] = controller_i(t_k, r_i[k], y_i[k])    (``controllers.batch``: one call for all)
    i*_i[k]    = I_cmd,i[k − n_d,i] + d_u,i[k]
    V_i[k]     = current loop_i(i*_i[k], I_m,i[k])
    physics over [t_k, t_k+1) with V_i[k] held and f_i[k] applied (one ``mj_step`` for all)

A member that is lost (by ``sim.status``'s rules) or whose controller fails is frozen at that
tick: its trace ends at its last good sample and its outcome carries the time, as its single
run's does, while the others go on.  Each member's trace and outcome are its single run's
(``sim.runner.run``) bit for bit: the batch repeats the single loop's arithmetic element-wise
(``tests/test_batch.py`` compares them; the LQR's matrix products may differ by round-off).

The runs must share the control rate and the duration; fault schedules are not batched (a
config with faults is refused: run it alone).  A controller that reads the measured current
(``controllers.base.measures_current``) makes the batch run its members one after the other,
each its own ``sim.runner.run``.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Sequence
from typing import cast

import numpy as np

from maglev.controllers.base import measures_current
from maglev.controllers.batch import BatchCurrentLoop, BatchDelay, PerMember, batch_controller
from maglev.controllers.blocks import DelayLine
from maglev.controllers.current import CurrentLoop
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.loop import TRACE_COLUMNS, Outcome, Trace
from maglev.sim.runner import PreparedRun, RunResult, prepare, run
from maglev.sim.status import BallMonitor, RunStatus, check_command
from maglev.twin.batch import BatchPlant


def check_batchable(configs: Sequence[RunConfig]) -> None:
    """ConfigError unless the configs can run in one batch: one rate, one duration, no faults."""
    if not configs:
        raise ConfigError("simulate_batch: no configurations given")
    first = configs[0]
    for i, c in enumerate(configs):
        if c.rate_hz != first.rate_hz:
            raise ConfigError(
                f"simulate_batch: config {i} has rate_hz = {c.rate_hz!r} Hz, config 0 {first.rate_hz!r} Hz: "
                "a batch steps one control period"
            )
        if c.samples != first.samples:
            raise ConfigError(
                f"simulate_batch: config {i} runs {c.samples} samples ({c.duration_s!r} s), config 0 "
                f"{first.samples} ({first.duration_s!r} s): a batch runs one duration"
            )


def simulate_batch(configs: Sequence[RunConfig | PreparedRun]) -> list[RunResult]:
    """Run every config (or prepared run) in one batch; the results in the configs' order.

    ``wall_time_s`` of each result is its share of the batch's simulation: the lock-step loop's
    wall time (the batch model built, not the controllers designed) divided by the members."""
    prepared = [c if isinstance(c, PreparedRun) else prepare(c) for c in configs]
    check_batchable([p.config for p in prepared])
    if any(measures_current(p.controller) for p in prepared):  # it reads the current: each its own run
        return [run(p, progress=False) for p in prepared]
    for i, p in enumerate(prepared):
        if p.faults is not None:
            raise ConfigError(
                f"simulate_batch: config {i} has fault schedules, which the batch does not run: run it alone"
            )
    traces, outcomes, wall = _simulate(prepared)
    share = wall / len(prepared)
    return [
        RunResult(p.config, trace, outcome, share, p.plant.voltage_limit_V, p.target_m, p.config.controller_label)
        for p, trace, outcome in zip(prepared, traces, outcomes)
    ]


def _schedule(prepared: Sequence[PreparedRun], name: str, n: int) -> np.ndarray | None:
    """A disturbance as (samples, N), zero where a member has none; None if none has it."""
    if not any(name in p.disturbances for p in prepared):
        return None
    out = np.zeros((n, len(prepared)))
    for i, p in enumerate(prepared):
        if name in p.disturbances:
            out[:, i] = p.disturbances[name]
    return out


def _simulate(prepared: Sequence[PreparedRun]) -> tuple[list[Trace], list[Outcome], float]:
    """The lock-step loop (module docstring), and its wall time [s]."""
    configs = [p.config for p in prepared]
    members = [p.plant for p in prepared]
    plant = BatchPlant(members, [c.plant_overrides() for c in configs])
    N, n, dt = plant.n, configs[0].samples, members[0].control_period_s
    limits = [c.controller_time_limit_s for c in configs]
    controller = batch_controller([p.controller for p in prepared], limits)
    per_member = isinstance(controller, PerMember)
    loop = BatchCurrentLoop([cast(CurrentLoop, p.current_loop) for p in prepared])
    delay = BatchDelay([DelayLine(c.delay_samples, initial=m.current_A) for c, m in zip(configs, members)])
    reference = np.stack([p.reference_m for p in prepared], axis=1)  # (samples, N)
    d_y = _schedule(prepared, "output_disturbance_m", n)
    d_u = _schedule(prepared, "input_disturbance_A", n)
    force = _schedule(prepared, "force_disturbance_N", n)
    monitors = [BallMonitor(m) for m in members]
    airborne = np.array([m.airborne for m in monitors])
    on_post_gap = plant.on_post_gap_m

    cols = {name: np.zeros((n, N)) for name in TRACE_COLUMNS if name != "time_s"}
    ref_col, gap_col, meas_col, vel_col = cols["ref_m"], cols["gap_m"], cols["gap_meas_m"], cols["velocity_m_s"]
    cur_col, imeas_col, cmd_col, volt_col = (
        cols["current_A"],
        cols["current_meas_A"],
        cols["current_cmd_A"],
        cols["voltage_V"],
    )
    active = np.ones(N, dtype=bool)
    rows = [n] * N
    ends: list[tuple[RunStatus, float, str, dict | None] | None] = [None] * N
    t0 = plant.time_s
    initial = (t0, plant.gap_m, plant.velocity_m_s, plant.current_A)
    data, gi, vi, ai = plant.data, plant.gap_index, plant.velocity_index, plant.current_index
    qpos, qvel, act = data.qpos, data.qvel, data.act
    measure_gap, measure_current = plant.sensors.measure_gap_m, plant.sensors.measure_current_A

    lost = [0]  # members frozen so far

    def freeze(which, k: int, t: float, status: RunStatus, message: str, error=None) -> None:
        for i in which:
            active[i] = False
            rows[i] = k
            ends[i] = (status, t, message, error)
            lost[0] += 1

    start = time.perf_counter()
    watchdog = controller.watchdog if per_member else contextlib.nullcontext()
    # frozen members compute garbage, which nobody reads
    with np.errstate(all="ignore"), watchdog:
        for k in range(n):
            gap, velocity, current = qpos[gi], qvel[vi], act[ai]
            t = t0 + k * dt
            ref = reference[k]
            # sim.status's rules, per member, wherever the ball is not plainly levitating
            flying = np.isfinite(velocity + current) & (gap > 0.0) & (gap < on_post_gap) & airborne
            for i in np.flatnonzero(active & ~flying).tolist() if not flying.all() else []:
                loss = monitors[i].check(t, float(ref[i]), float(gap[i]), float(velocity[i]), float(current[i]))
                airborne[i] = monitors[i].airborne
                if loss is not None:
                    freeze([i], k, t, *loss)
            if lost[0] == N:
                break
            y = measure_gap(gap)
            if d_y is not None:
                y = y + d_y[k]
            i_meas = measure_current(current)
            if per_member:
                i_cmd = controller.step(t, ref, y, active)
                for i in [i for i in controller.errors if active[i]]:
                    message, error = controller.errors[i]
                    freeze([i], k, t, RunStatus.CONTROLLER_ERROR, message, error)
            else:
                i_cmd = controller.step(t, ref, y)
                finite = np.isfinite(i_cmd)
                for i in np.flatnonzero(active & ~finite).tolist() if not finite.all() else []:
                    message = f"the controller returned {float(i_cmd[i])}"
                    error = {"type": "ControllerError", "message": message, "traceback": ""}
                    freeze([i], k, t, RunStatus.CONTROLLER_ERROR, message, error)
            i_star = delay.step(i_cmd)
            if d_u is not None:
                i_star = i_star + d_u[k]
            voltage = loop.step(i_star, i_meas)
            if force is not None:
                plant.apply_force(force[k])
            ref_col[k], gap_col[k], meas_col[k], vel_col[k] = ref, gap, y, velocity
            cur_col[k], imeas_col[k], cmd_col[k], volt_col[k] = current, i_meas, i_cmd, voltage
            finite = np.isfinite(i_cmd + voltage)
            for i in np.flatnonzero(active & ~finite).tolist() if not finite.all() else []:
                loss = check_command(float(i_cmd[i]), float(voltage[i]))
                if loss is not None:
                    freeze([i], k, t, *loss)
            plant.step(voltage, active.copy() if lost[0] else None, (gap, velocity, current))

    wall = time.perf_counter() - start
    time_s = t0 + np.arange(n) * dt  # simulate's t0 + k·T, element-wise
    # the members' columns, one big column at a time (the batch's trace is never held twice)
    del ref_col, gap_col, meas_col, vel_col, cur_col, imeas_col, cmd_col, volt_col
    time_s.flags.writeable = False  # every member's time column is a view of this one grid
    columns: list[dict[str, np.ndarray]] = [{"time_s": time_s[: rows[i]]} for i in range(N)]
    for name in list(cols):
        big = cols.pop(name)
        for i in range(N):
            columns[i][name] = big[: rows[i], i].copy()
        del big
    traces, outcomes = [], []
    for i in range(N):
        r = rows[i]
        traces.append(Trace({name: columns[i][name] for name in TRACE_COLUMNS}))
        # the last good state is the last recorded sample's (simulate's last_good)
        c = columns[i]
        good = (
            (
                float(time_s[r - 1]),
                float(c["gap_m"][r - 1]),
                float(c["velocity_m_s"][r - 1]),
                float(c["current_A"][r - 1]),
            )
            if r
            else (t0, float(initial[1][i]), float(initial[2][i]), float(initial[3][i]))
        )
        state = dict(zip(("time_s", "gap_m", "velocity_m_s", "current_A"), good))
        end = ends[i]
        if end is None:
            outcomes.append(Outcome(RunStatus.OK, float(time_s[r - 1]) if r else t0, "", state, None))
        else:
            status, t_end, message, error = end
            outcomes.append(Outcome(status, t_end, message, state, error))
    return traces, outcomes, wall


__all__ = ["check_batchable", "simulate_batch"]
