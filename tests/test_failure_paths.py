"""Where things go wrong, the single run and the batch agree, and are right: a state MuJoCo
reset is the member's loss (diverged, at the time and with the warning), never ``ok``; the
batch parks that member and goes on; MuJoCo's warnings are counted per member and never reach
``MUJOCO_LOG.TXT``; a sweep retries only a worker that died."""

from __future__ import annotations

import concurrent.futures
from concurrent.futures.process import BrokenProcessPool

import mujoco
import numpy as np
import pytest

from maglev.sim.batch import simulate_batch
from maglev.sim.config import RunConfig
from maglev.sim.runner import run
from maglev.sim.status import RunStatus
from maglev.sim.stepper import LoopStepper
from maglev.twin.batch import BatchPlant
from maglev.twin.plant import Plant
from maglev.twin.warnings import captured_warnings

#: the issue's probe: a force no state survives, from the first sample
PROBE = RunConfig(
    duration_s=0.05, disturbance="force", disturbance_start_s=0.0, disturbance_force_N=1e308, controller="eimc"
)


def assert_same(single, batched) -> None:
    assert batched.outcome == single.outcome
    assert (batched.mujoco_warnings, batched.mujoco_warning) == (single.mujoco_warnings, single.mujoco_warning)
    for name, column in single.trace.columns.items():
        np.testing.assert_array_equal(batched.trace[name], column, err_msg=name)


def test_a_state_mujoco_resets_is_divergence_in_a_run_and_in_a_batch_alike(tmp_path, monkeypatch):
    """The probe, from the post and levitating, beside a member that keeps its ball: MuJoCo
    resets the state in the first period (its bad-acceleration warning), so the run is lost at
    t = T with one row (the state it was given), not ``ok`` with a teleported ball."""
    monkeypatch.chdir(tmp_path)  # where MuJoCo would write MUJOCO_LOG.TXT
    configs = [
        PROBE,
        PROBE.with_overrides({"initial": "levitating", "seed": 3, "disturbance_start_s": 0.02}),
        RunConfig(duration_s=0.05, seed=4),
    ]
    singles = [run(c, progress=False) for c in configs]
    batched = simulate_batch(configs)
    for single, member in zip(singles, batched):
        assert_same(single, member)
    lost, later, kept = singles
    assert lost.outcome.status is RunStatus.DIVERGED and lost.outcome.t_end_s == pytest.approx(1e-3)
    assert len(lost.trace) == 1 and "QACC" in lost.outcome.message
    assert lost.mujoco_warnings == 1 and "QACC at DOF 0" in lost.mujoco_warning
    assert later.outcome.status is RunStatus.DIVERGED and later.outcome.t_end_s == pytest.approx(0.021)
    assert kept.outcome.status is RunStatus.OK and kept.mujoco_warnings == 0
    assert not list(tmp_path.iterdir())


def test_a_member_reset_where_its_gate_saw_no_contact_is_parked_and_the_others_go_on(monkeypatch, tmp_path):
    """A force the members' contact gates do not bound: the batch's own step is reset by
    MuJoCo; it is stepped again from the period's start without member 1, which is lost with
    its own warning (its own DOF), while members 0 and 2 step as their single plants do."""
    monkeypatch.chdir(tmp_path)
    singles = [Plant() for _ in range(3)]
    for p in singles:
        p.reset_levitating(0.008)
    batch = BatchPlant([Plant() for _ in range(3)], [{}] * 3)
    for p in batch.members:
        p.reset_levitating(0.008)
    batch.load_members()
    voltage = np.full(3, singles[0].params.resistance_ohm * singles[0].current_A)
    with batch.capture_warnings() as warned:
        batch.apply_force(np.array([0.0, 1e308, 0.0]))
        batch.step(voltage)
        assert [i for i, _ in batch.resets] == [1]
        assert batch.resets[0][1] == (int(mujoco.mjtWarning.mjWARN_BADQACC), 0)
        batch.step(voltage)
        assert batch.resets == []
    for i in (0, 2):
        singles[i].step(voltage[i])
        singles[i].step(voltage[i])
        assert (batch.gap_m[i], batch.velocity_m_s[i], batch.current_A[i]) == singles[i].state()
    assert [w.count for w in warned] == [0, 1, 0] and "QACC at DOF 0." in warned[1].first
    assert batch.parked.tolist() == [False, True, False] and np.isfinite(batch.gap_m).all()
    assert not list(tmp_path.iterdir())


def test_the_stepper_ends_a_run_whose_state_mujoco_reset(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    plant = Plant()
    plant.reset_levitating(0.008)
    stepper = LoopStepper(plant)
    stepper.observe(0.008)
    plant.apply_force(1e308)
    with captured_warnings() as warned:  # the stepper's caller (the environment) hears MuJoCo's warning
        stepper.act(plant.params.resistance_ohm * plant.current_A)
    assert stepper.status is RunStatus.DIVERGED and "QACC" in stepper.message
    assert stepper.time_s == pytest.approx(1e-3) and warned.count == 1
    assert not list(tmp_path.iterdir())


class _Raising(RuntimeError):
    pass


def test_a_sweep_records_a_task_that_raised_on_its_points_and_retries_only_a_dead_worker(monkeypatch):
    """A task whose code raised is recorded on each of its points (status error, the
    exception) and counted, never retried; a broken pool's task is retried."""
    from maglev.sweep import execution

    calls: list[list[int]] = []

    def task(scenario, base, chunk, seed, min_batch):
        calls.append([i for i, _ in chunk])
        if chunk[0][0] == 0:
            raise _Raising("a bug in the task")
        if calls.count(calls[-1]) == 1:  # the second task's first attempt: its worker died
            raise BrokenProcessPool("a worker died")
        return [[{"index": i, "status": "ok"}] for i, _ in chunk]

    monkeypatch.setattr(execution, "run_points", task)
    points = [{"seed": s} for s in range(4)]
    stats: dict = {}
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        rows = execution.run_sweep("servo", {}, points, pool, progress=False, stats=stats, batch=2)
    assert [r["status"] for r in rows] == ["error", "error", "ok", "ok"]
    assert all(r["error"] == "_Raising: a bug in the task" and r["seed"] == i for i, r in enumerate(rows[:2]))
    assert stats["task_errors"] == 2 and stats["retries"] == 2  # the dead worker's two points, once
    assert sorted(map(tuple, calls)) == [(0, 1), (2, 3), (2, 3)]
    assert execution.worker_died(BrokenProcessPool())
    assert not execution.worker_died(FloatingPointError())
