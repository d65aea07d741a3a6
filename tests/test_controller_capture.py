"""sim.failure: what a controller hands back and what it raises is captured once, in the same
words in a single run and as a batch's member; whose fault a factory's or a reset's
exception is, is decided by the user's own frames (sim.errors)."""

from __future__ import annotations

import contextlib
import dataclasses
import fractions
import time
from decimal import Decimal

import numpy as np
import pytest

from maglev.sim import registry
from maglev.sim.batch import simulate_batch
from maglev.sim.build import build_controller
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.runner import prepare, run
from maglev.sim.status import RunStatus

SHORT = RunConfig(duration_s=0.05, controller_time_limit_s=0.05)


class Returning:
    """A user's controller: 0.5 A, then ``value`` from its 10th step (a bool, a str, …)."""

    def __init__(self, value, dt=1e-3):
        self.value, self.dt, self.steps = value, dt, 0

    def reset(self, initial_gap_m=None):
        self.steps = 0

    def step(self, t_s, ref_m, gap_meas_m):
        self.steps += 1
        return self.value if self.steps >= 10 else 0.5


class _Harness(BaseException):
    """Not an Exception: a user's BaseException of their own."""


class Raising(Returning):
    def step(self, t_s, ref_m, gap_meas_m):
        if super().step(t_s, ref_m, gap_meas_m) is self.value:
            raise type(self.value)(*self.value.args)  # a new one each time: a traceback of its own
        return 0.5


class Stubborn(Returning):
    """Its 10th step sleeps on after the watchdog's first ControllerTimeout (it catches every
    BaseException once): the watchdog raises again while the step is overdue."""

    def step(self, t_s, ref_m, gap_meas_m):
        if super().step(t_s, ref_m, gap_meas_m) is not self.value:
            return 0.5
        with contextlib.suppress(BaseException):  # the point: a step that swallows the first
            time.sleep(10.0)
        time.sleep(10.0)
        return 0.5


def single_and_batched(controllers):
    """Each controller's single run, and the batch of all (one object per member)."""

    def prepared():
        return [
            dataclasses.replace(prepare(SHORT.with_overrides({"seed": i})), controller=c())
            for i, c in enumerate(controllers)
        ]

    return [run(p, progress=False) for p in prepared()], simulate_batch(prepared())


NOT_REAL = [True, np.bool_(False), "1.0", Decimal("1.0"), 1 + 0j, np.complex128(1.0), np.array([1.0]), None]


def test_a_command_that_is_not_a_real_number_is_the_controllers_error_naming_its_type():
    singles, batched = single_and_batched([lambda v=v: Returning(v) for v in NOT_REAL])
    for value, single, member in zip(NOT_REAL, singles, batched):
        assert single.outcome.status is RunStatus.CONTROLLER_ERROR
        assert f"returned {type(value).__name__} " in single.outcome.message
        assert "not a real number" in single.outcome.message
        assert single.outcome.t_end_s == pytest.approx(0.009) and len(single.trace) == 9
        assert member.outcome == single.outcome


REAL = [np.float32(0.5), np.int64(1), fractions.Fraction(1, 2), 1, np.float64(0.25)]


def test_a_real_number_of_any_kind_is_a_command():
    singles, batched = single_and_batched([lambda v=v: Returning(v) for v in REAL])
    for value, single, member in zip(REAL, singles, batched):
        assert single.outcome.status is not RunStatus.CONTROLLER_ERROR, single.outcome.message
        assert single.trace["current_cmd_A"][-1] == float(value)
        assert member.outcome == single.outcome
        np.testing.assert_array_equal(member.trace["gap_m"], single.trace["gap_m"])


def test_any_base_exception_of_a_step_is_its_error_but_keyboard_interrupt_and_system_exit_pass():
    raising = [_Harness("theirs"), GeneratorExit(), ArithmeticError("a bug")]
    singles, batched = single_and_batched([lambda e=e: Raising(e) for e in raising])
    for error, single, member in zip(raising, singles, batched):
        assert single.outcome.status is RunStatus.CONTROLLER_ERROR
        assert single.outcome.message == f"the controller raised {type(error).__name__}"
        assert single.outcome.error["traceback"].startswith("Traceback (most recent call last):")
        assert "in step" in single.outcome.error["traceback"] and "sim/loop.py" not in single.outcome.error["traceback"]
        assert member.outcome == single.outcome  # the traceback too: the step's own frames
    for stop in (KeyboardInterrupt(), SystemExit(3)):
        config = dataclasses.replace(prepare(SHORT), controller=Raising(stop))
        with pytest.raises(type(stop)):
            run(config, progress=False)


def test_the_watchdog_raises_again_while_a_step_stays_overdue():
    start = time.perf_counter()
    (single,), (member,) = single_and_batched([lambda: Stubborn(None)])
    assert time.perf_counter() - start < 2.0  # two stopped steps of 20 s in all
    assert (
        single.outcome.status is RunStatus.CONTROLLER_ERROR and "did not return within 0.05 s" in single.outcome.message
    )
    assert member.outcome.message == single.outcome.message
    # the same words batched and single: the type and the step's own traceback
    assert {k: v for k, v in member.outcome.error.items() if k != "message"} == {
        k: v for k, v in single.outcome.error.items() if k != "message"
    }
    assert "time.sleep(10.0)" in single.outcome.error["traceback"]


def _base_exception_factory(params, plant):
    raise _Harness("the factory's own")


def _misusing_factory(params, plant):
    """Calls this package's code with what it cannot take: the user's fault, not ours."""
    from maglev.controllers.blocks import saturate

    return saturate("three", 0.0, 3.0)  # a TypeError raised in maglev's own frame


class _FailingReset(Returning):
    def reset(self, initial_gap_m=None):
        raise _Harness("the reset's own")


@pytest.mark.parametrize(
    "factory, words",
    [
        (_base_exception_factory, "its factory failed (_Harness: the factory's own, test_controller_capture.py:"),
        (_misusing_factory, "its factory failed (TypeError: '<' not supported"),
    ],
)
def test_a_factorys_exception_through_the_users_module_is_their_input_failing(factory, words):
    ref = registry.register(factory, name=f"capture_{factory.__name__.strip('_')}")
    with pytest.raises(ConfigError, match=None) as caught:
        build_controller(RunConfig(controller=ref))
    assert words in str(caught.value) and "\n" not in str(caught.value)


def test_a_resets_exception_is_the_users_input_failing():
    ref = registry.register_instance(_FailingReset(0.5))
    with pytest.raises(ConfigError) as caught:
        run(SHORT.with_overrides({"controller": ref}), progress=False)
    assert "its reset() failed (_Harness: the reset's own, test_controller_capture.py:" in str(caught.value)
