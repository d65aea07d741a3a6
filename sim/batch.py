"""N runs of one scenario in lock-step: ``sim.loop.simulate``'s tick over a ``twin.batch.BatchPlant``.

Tick k, at t_k = t_0 + k·T, for every member i still running, in ``simulate``'s order:

    status(x_b,i(t_k), r_i[k])           (``sim.status.BallMonitor``, the member's own)
    y_i[k]     = sensor_i(x_b,i(t_k)) + d_y,i[k],     I_m,i[k] = current sensor_i(I_i(t_k))
    I_cmd,i[k] = controller_i(t_k, r_i[k], y_i[k])    (``controllers.batched``: one call for all)
    i*_i[k]    = I_cmd,i[k − n_d,i] + d_u,i[k]
    V_i[k]     = current loop_i(i*_i[k], I_m,i[k])
    physics over [t_k, t_k+1) with V_i[k] held and f_i[k] applied (one ``mj_step`` for all)

A member that is lost (by ``sim.status``'s rules, MuJoCo resetting its state among them) or
whose controller fails is frozen at that tick: its trace ends at its last good sample and its
outcome carries the time, as its single run's does, while the others go on.  MuJoCo's
warnings are counted per member (``BatchPlant.capture_warnings``), as ``sim.runner.run``
counts a single run's.  Each member's trace and outcome are its single run's
(``sim.runner.run``) bit for bit: the batch repeats the single loop's arithmetic element-wise
(``tests/test_batch.py`` compares them; the LQR's matrix products may differ by round-off).

The runs must share the control rate and the duration; fault schedules are not batched (a
config with faults is refused: run it alone).  A controller that reads the measured current
(``controllers.base.measures_current``) makes the batch run its members one after the other,
each its own ``sim.runner.run``.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Sequence
from typing import cast

import numpy as np

from maglev.controllers.base import measures_current
from maglev.controllers.batched.blocks import BatchDelay
from maglev.controllers.batched.current import BatchCurrentLoop
from maglev.controllers.current import CurrentLoop
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.failure import Failure, returned
from maglev.sim.loop import TRACE_COLUMNS, Outcome, Trace
from maglev.sim.members import PerMember, batch_controller
from maglev.sim.runner import PreparedRun, RunResult, prepare, run
from maglev.sim.status import RunStatus
from maglev.sim.stepper import BatchStepper
from maglev.twin.batch import BatchPlant
from maglev.twin.warnings import CapturedWarnings, captured_warnings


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
    prepared, early = [], []
    for c in configs:  # a config's warnings while it is prepared are its own (sim.runner.run's)
        with captured_warnings() as warned:
            prepared.append(c if isinstance(c, PreparedRun) else prepare(c))
        early.append(warned)
    check_batchable([p.config for p in prepared])
    if any(measures_current(p.controller) for p in prepared):  # it reads the current: each its own run
        return [_counting(run(p, progress=False), before) for p, before in zip(prepared, early)]
    for i, p in enumerate(prepared):
        if p.faults is not None:
            raise ConfigError(
                f"simulate_batch: config {i} has fault schedules, which the batch does not run: run it alone"
            )
    traces, outcomes, warnings, wall = _simulate(prepared)
    share = wall / len(prepared)
    results = []
    for p, trace, outcome, before, during in zip(prepared, traces, outcomes, early, warnings):
        result = RunResult(
            p.config, trace, outcome, share, p.plant.voltage_limit_V, p.target_m, p.config.controller_label
        )
        result.mujoco_warnings, result.mujoco_warning = during.count, during.first
        results.append(_counting(result, before))
    return results


def _counting(result: RunResult, before) -> RunResult:
    """``result`` with the warnings its preparation raised counted first, as ``sim.runner.run``
    counts a config's (``before``: the preparation's ``captured_warnings``)."""
    result.mujoco_warnings += before.count
    result.mujoco_warning = before.first or result.mujoco_warning
    return result


def _schedule(prepared: Sequence[PreparedRun], name: str, n: int) -> np.ndarray | None:
    """A disturbance as (samples, N), zero where a member has none; None if none has it."""
    if not any(name in p.disturbances for p in prepared):
        return None
    out = np.zeros((n, len(prepared)))
    for i, p in enumerate(prepared):
        if name in p.disturbances:
            out[:, i] = p.disturbances[name]
    return out


def _simulate(
    prepared: Sequence[PreparedRun],
) -> tuple[list[Trace], list[Outcome], list[CapturedWarnings], float]:
    """The lock-step loop (module docstring): the traces, outcomes, MuJoCo's warnings per
    member, and its wall time [s]."""
    configs = [p.config for p in prepared]
    members = [p.plant for p in prepared]
    plant = BatchPlant(members, [c.plant_overrides() for c in configs])
    N, n = plant.n, configs[0].samples
    limits = [c.controller_time_limit_s for c in configs]
    controller = batch_controller([p.controller for p in prepared], limits)
    per_member = isinstance(controller, PerMember)
    loop = BatchCurrentLoop([cast(CurrentLoop, p.current_loop) for p in prepared])
    stepper = BatchStepper(plant, loop, BatchDelay.of_size(N, max(c.delay_samples for c in configs)))
    stepper.start(np.ones(N, dtype=bool), [c.delay_samples for c in configs])
    reference = np.stack([p.reference_m for p in prepared], axis=1)  # (samples, N)
    d_y = _schedule(prepared, "output_disturbance_m", n)
    d_u = _schedule(prepared, "input_disturbance_A", n)
    force = _schedule(prepared, "force_disturbance_N", n)

    cols = {name: np.zeros((n, N)) for name in TRACE_COLUMNS if name != "time_s"}
    ref_col, gap_col, meas_col, vel_col = cols["ref_m"], cols["gap_m"], cols["gap_meas_m"], cols["velocity_m_s"]
    cur_col, imeas_col, cmd_col, volt_col = (
        cols["current_A"],
        cols["current_meas_A"],
        cols["current_cmd_A"],
        cols["voltage_V"],
    )
    errors: dict[int, dict[str, str]] = {}
    t0 = plant.time_s
    initial = (t0, plant.gap_m, plant.velocity_m_s, plant.current_A)
    running = stepper.running

    start = time.perf_counter()
    watchdog = controller.watchdog if per_member else contextlib.nullcontext()
    # members whose runs ended compute garbage, which nobody reads
    with np.errstate(all="ignore"), watchdog, plant.capture_warnings() as warned:
        for k in range(n):
            ref = reference[k]
            y, i_meas = stepper.observe(ref)  # sim.status's rules at t_k, then the readings
            if not running.any():
                break
            if d_y is not None:
                y = y + d_y[k]
            t = t0 + k * stepper.dt
            if per_member:
                i_cmd = controller.step(t, ref, y, running)
                failed = [i for i in controller.errors if running[i]]
            else:
                i_cmd = controller.step(t, ref, y)
                failed = np.flatnonzero(running & ~np.isfinite(i_cmd)).tolist() if not np.isfinite(i_cmd).all() else []
            for i in failed:  # sim.failure's words, as the single run's
                failure = (
                    controller.errors[i] if per_member else returned(float(i_cmd[i]), float(i_cmd[i]), 0, math.inf)
                )
                message, errors[i] = cast(Failure, failure)
                stepper.lose(i, (RunStatus.CONTROLLER_ERROR, message))
            if force is not None:
                plant.apply_force(force[k])
            ref_col[k], gap_col[k], meas_col[k], vel_col[k] = ref, stepper.gap_m, y, stepper.velocity_m_s
            cur_col[k], imeas_col[k], cmd_col[k] = stepper.current_A, i_meas, i_cmd
            volt_col[k] = stepper.act(i_cmd, None if d_u is None else d_u[k])

    wall = time.perf_counter() - start
    ended = stepper.end
    rows = [int(stepper.k[i]) if ended[i] is not None else n for i in range(N)]
    ends_s = stepper.time_s
    time_s = t0 + np.arange(n) * stepper.dt  # simulate's t0 + k·T, element-wise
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
        end = ended[i]
        if end is None:
            outcomes.append(Outcome(RunStatus.OK, float(time_s[r - 1]) if r else t0, "", state, None))
        else:
            status, message = end
            outcomes.append(Outcome(status, float(ends_s[i]), message, state, errors.get(i)))
    return traces, outcomes, warned, wall


__all__ = ["check_batchable", "simulate_batch"]
