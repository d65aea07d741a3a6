"""The batch is its members' single runs, bit for bit, on the failure paths too.

Hypothesis draws batches of configurations (plant constants, command delays, disturbances up
to a force no state survives, seeds, rates, starts on the post and levitating, sensors with and
without noise) and controllers (the built-in laws, vectorised when a batch is all of one, and
users' controllers that lose the ball, return NaN, ±inf, a bool, a str or a complex, raise an
Exception or a BaseException of their own, or take a step that never returns), and checks
that each member's trace, outcome (status, time, message, last good state, error with its
traceback) and MuJoCo warnings equal its single run's.

The default suite draws a few batches of short runs (seconds); ``-m slow`` draws many more.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from maglev.sim.batch import simulate_batch
from maglev.sim.config import RunConfig
from maglev.sim.runner import prepare, run

LIMIT_S = 0.02  # the time limit of a step that never returns: a stopped step costs ~25 ms


class _Theirs(BaseException):
    """A user's BaseException that is not an Exception."""


class Faulty:
    """A user's controller: the built-in law it wraps, until its ``at``-th step, and from
    there what ``mode`` says (a command that loses the ball, one that is not a finite real
    number, an exception, or a step that never returns)."""

    def __init__(self, inner, mode: str, at: int):
        self.inner, self.mode, self.at, self.dt, self.steps = inner, mode, at, inner.dt, 0

    def reset(self, initial_gap_m=None):
        self.inner.reset(initial_gap_m)
        self.steps = 0

    def step(self, t_s, ref_m, gap_meas_m):
        self.steps += 1
        command = self.inner.step(t_s, ref_m, gap_meas_m)
        if self.steps < self.at:
            return command
        mode = self.mode
        if mode == "full":
            return 3.0  # the ball flies into the magnet
        if mode == "off":
            return 0.0  # it drops onto the post
        if mode == "raise":
            raise ValueError(f"step {self.steps}")
        if mode == "theirs":
            raise _Theirs(f"step {self.steps}")
        if mode == "hang":
            time.sleep(10.0)
        return {"nan": float("nan"), "inf": -np.inf, "bool": True, "str": "1.0", "complex": 1j}.get(mode, command)


MODES = ["none", "full", "off", "raise", "theirs", "hang", "nan", "inf", "bool", "str", "complex"]


@st.composite
def members(draw, samples_s: float, rate_hz: float, law: str | None):
    """One member: its configuration and the user's fault of its controller (or none)."""
    disturbance = draw(st.sampled_from(["none", "force", "output", "input"]))
    config = RunConfig(
        controller=law or draw(st.sampled_from(["eimc", "piv", "imc", "lqr"])),
        rate_hz=rate_hz,
        duration_s=samples_s,
        seed=draw(st.integers(0, 2**16)),
        km=6.5e-5 * (1 + draw(st.floats(-0.1, 0.1))),
        mass_kg=0.068 * (1 + draw(st.floats(-0.1, 0.1))),
        delay_ms=draw(st.sampled_from([0.0, 1.0, 2.0])) if rate_hz == 1000.0 else 0.0,
        initial=draw(st.sampled_from(["post", "levitating"])),
        ideal_sensor=draw(st.booleans()),
        noise_std_mm=draw(st.sampled_from([0.0, 0.005])),
        disturbance=disturbance,
        disturbance_force_N=draw(st.sampled_from([0.05, -0.3, 1e308, -1e308])),
        disturbance_output_mm=draw(st.sampled_from([0.2, -1.0])),
        disturbance_input_A=draw(st.sampled_from([0.1, -0.5])),
        disturbance_start_s=draw(st.sampled_from([0.0, samples_s / 3])),
    )
    mode = "none" if law is not None else draw(st.sampled_from(MODES))
    if mode == "hang":  # the others keep the default limit: a loaded machine's slow step is no failure
        config = config.with_overrides({"controller_time_limit_s": LIMIT_S})
    return config, mode, draw(st.integers(1, int(samples_s * rate_hz)))


@st.composite
def batches(draw):
    rate_hz = draw(st.sampled_from([1000.0, 500.0]))
    duration_s = draw(st.sampled_from([0.03, 0.08]))
    # one law for all (vectorised, failing only by its plant) or a mix with users' controllers
    law = draw(st.sampled_from([None, "eimc", "piv", "imc", "lqr"]))
    return draw(st.lists(members(duration_s, rate_hz, law), min_size=1, max_size=4))


def _prepared(drawn):
    runs = []
    for config, mode, at in drawn:
        ready = prepare(config)
        if mode != "none":
            ready = dataclasses.replace(ready, controller=Faulty(ready.controller, mode, at))
        runs.append(ready)
    return runs


def assert_parity(drawn) -> None:
    singles = [run(p, progress=False) for p in _prepared(drawn)]
    batched = simulate_batch(_prepared(drawn))
    for (config, mode, at), single, member in zip(drawn, singles, batched):
        where = f"{config.controller}, {mode} at step {at}: {single.outcome.status}"
        assert member.outcome == single.outcome, where
        assert (member.mujoco_warnings, member.mujoco_warning) == (single.mujoco_warnings, single.mujoco_warning)
        assert list(member.trace.columns) == list(single.trace.columns)
        for name, column in single.trace.columns.items():
            np.testing.assert_array_equal(member.trace[name], column, err_msg=f"{where}: {name}")


def _member(mode: str = "none", at: int = 10, **settings) -> tuple[RunConfig, str, int]:
    base = {"duration_s": 0.03, "initial": "levitating"} | (
        {"controller_time_limit_s": LIMIT_S} if mode == "hang" else {}
    )
    return RunConfig(**(base | settings)), mode, at


#: every way a run ends, walked on every run of the suite (the draws add the variety)
PATHS = [
    # users' controllers, one object per member: each failure of theirs, a lost ball each way
    [_member(m, seed=i) for i, m in enumerate(["raise", "theirs", "nan", "inf", "bool", "str", "complex", "none"])],
    [_member(m, at=1, duration_s=0.15, seed=i) for i, m in enumerate(["full", "off", "hang"])],
    # a vectorised law: MuJoCo resets a member's state (a force no state survives), on the
    # post and levitating, beside one that keeps its ball
    [
        _member(disturbance="force", disturbance_force_N=1e308, disturbance_start_s=0.0),
        _member(disturbance="force", disturbance_force_N=-1e308, disturbance_start_s=0.01, initial="post"),
        _member(seed=5, delay_ms=2.0),
    ],
]


@pytest.mark.parametrize("drawn", PATHS, ids=["their-failures", "lost-balls-and-a-timeout", "mujoco-resets"])
def test_each_member_is_its_single_run_on_every_failure_path(drawn):
    assert_parity(drawn)
    statuses = {run(p, progress=False).outcome.status.value for p in _prepared(drawn)}
    assert (
        statuses
        == [
            {"controller_error", "ok"},
            {"hit_magnet", "ball_dropped", "controller_error"},
            {"diverged", "ok"},
        ][PATHS.index(drawn)]
    )


_FAST = settings(max_examples=8, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)


@_FAST
@given(batches())
def test_each_member_is_its_single_run_where_things_go_wrong(drawn):
    assert_parity(drawn)


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(batches())
def test_each_member_is_its_single_run_where_things_go_wrong_at_length(drawn):
    assert_parity(drawn)
