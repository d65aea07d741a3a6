"""The run loop's tick, one call at a time, for a front-end that chooses each command itself
(the Gymnasium environment).

Tick k, at t_k = t_0 + k·T, in ``sim.loop.simulate``'s order:

    observe(r[k])   the ball's status at t_k (``sim.status``), then
                    y[k] = sensor(x_b(t_k)),  I_m[k] = current sensor(I(t_k))
    act(u[k])       i*[k] = u[k − n_d]                           (transport delay, n_d samples)
                    V[k]  = current_loop(i*[k], I_m[k])          u a current command [A]
                          = i*[k]                                no current loop: u a voltage [V]
                    physics over [t_k, t_k+1) with V[k] held     (``Plant.step``: amplifier, MuJoCo)

A run ends when the status stops being ok: at ``observe`` for a lost ball, at ``act`` for a
non-finite command (the physics is then not stepped) or for a state MuJoCo reset within the
period (``twin.plant.state_reset``: diverged at t_k+1).  Fed a controller's commands, the
stepper reproduces ``simulate``'s trajectory bit for bit (``tests/test_stepper.py``);
disturbances and faults stay ``simulate``'s.

``BatchStepper`` is its array form over a ``twin.batch.BatchPlant``'s members (the batched
runs, ``sim.batch``, and the vector environment, ``maglev.gym.vector``): member i steps as
its own ``LoopStepper`` would.
"""

from __future__ import annotations

import math

import numpy as np

from maglev.controllers.batched.blocks import BatchDelay
from maglev.controllers.batched.current import BatchCurrentLoop
from maglev.controllers.blocks import DelayLine
from maglev.controllers.current import CurrentLoop
from maglev.sim.status import BallMonitor, BatchMonitor, Loss, RunStatus, check_command, reset_loss
from maglev.twin.batch import BatchPlant
from maglev.twin.plant import STATE_RESET_WARNINGS, Plant, state_reset


class RunEnded(RuntimeError):
    """``observe`` or ``act`` was called after the run had ended."""


class LoopStepper:
    """Drive ``plant`` one control period at a time, by the run loop's order and status rules.

    Parameters
    ----------
    plant : the twin, at the state the run starts from.
    current_loop : the PI current loop the command goes through (its period is the plant's);
        None: the command is the amplifier's voltage.
    command_delay_samples : n_d, the transport delay on the command [samples].

    Call :meth:`start` after resetting the plant (and the current loop) for a new run.
    """

    def __init__(self, plant: Plant, current_loop: CurrentLoop | None = None, command_delay_samples: int = 0):
        dt = plant.control_period_s
        if current_loop is not None and abs(current_loop.dt - dt) > 1e-12 * dt:
            raise ValueError(
                f"the current loop's dt {current_loop.dt!r} s must equal the plant's control period {dt!r} s"
            )
        self.plant = plant
        self.current_loop = current_loop
        self.command_delay_samples = command_delay_samples
        self.dt = dt
        self._command_name = "I_cmd" if current_loop is not None else "V_cmd"
        self.start()

    def start(self) -> None:
        """Begin a run at the plant's present state.

        The delay line starts full of the command that holds the plant as it is (the coil's
        current through a current loop, as ``simulate`` does; the amplifier's voltage without
        one), and the status rules start afresh.
        """
        plant = self.plant
        self.held_command = (
            plant.current_A if self.current_loop is not None else float(plant.data.ctrl[plant.actuator_index])
        )
        self._delay = DelayLine(self.command_delay_samples, initial=self.held_command)
        self._monitor = BallMonitor(plant)
        state_reset(plant.data)  # the counters cleared: a reset within the run is seen
        self._resets = memoryview(plant.data.warning.number)  # read as plain ints (sim.loop's way)
        self._t0 = plant.time_s
        self._current_meas_A = math.nan
        self.k = 0
        self.status: RunStatus = RunStatus.OK
        self.message = ""

    @property
    def t0_s(self) -> float:
        """t_0, the time the run started [s]."""
        return self._t0

    @property
    def current_meas_A(self) -> float:
        """I_m[k], the current the last ``observe`` measured [A] (NaN before one)."""
        return self._current_meas_A

    @property
    def time_s(self) -> float:
        """t_k = t_0 + k·T, the time of the present tick [s] (``simulate``'s arithmetic)."""
        return self._t0 + self.k * self.dt

    def observe(self, ref_m: float) -> tuple[float, float]:
        """The ball's status at t_k against the reference r[k] [m], and the readings
        (y[k] [m], I_m[k] [A]).  If the ball is lost, ``status`` says how; the readings are
        then those of the lost state (NaN for a state that is not finite)."""
        self._check_running()
        plant = self.plant
        gap, velocity, current = plant.state()
        lost = self._monitor.check(self.time_s, ref_m, gap, velocity, current)
        if lost is not None:
            self._end(lost)
            if lost[0] is RunStatus.DIVERGED:
                return math.nan, math.nan
        y = plant.measure_gap_m(gap)
        self._current_meas_A = plant.measure_current_A(current)
        return y, self._current_meas_A

    def act(self, command: float) -> float:
        """Apply u[k] (a current command [A], or a voltage [V] without a current loop) and
        advance the physics one period; returns the voltage the amplifier applied [V].

        A non-finite command (or voltage) ends the run as diverged, without stepping; a state
        MuJoCo reset within the period ends it as diverged at t_k+1."""
        self._check_running()
        delayed = self._delay.step(command)
        voltage = self.current_loop.step(delayed, self._current_meas_A) if self.current_loop is not None else delayed
        lost = check_command(command, voltage, self._command_name)
        if lost is not None:
            self._end(lost)
            return voltage
        applied = self.plant.step(voltage)
        self.k += 1
        resets, (q, v, a) = self._resets, STATE_RESET_WARNINGS
        if resets[q] or resets[v] or resets[a]:
            self._end(reset_loss(state_reset(self.plant.data)))  # type: ignore[arg-type]
        return applied

    def _end(self, lost: Loss) -> None:
        self.status, self.message = lost

    def _check_running(self) -> None:
        if self.status is not RunStatus.OK:
            raise RunEnded(
                f"the run ended at t = {self.time_s:g} s ({self.status.value}: {self.message}); start a new one"
            )


class BatchStepper:
    """``LoopStepper`` over the N members of a ``twin.batch.BatchPlant``, in arrays: member i
    steps, and ends its run, exactly as its own ``LoopStepper`` would (by ``sim.status``'s
    rules: ``BatchMonitor``; a state MuJoCo reset: ``BatchPlant.resets``).

    ``running`` says which members' runs go on; ``k`` is each member's tick, ``end`` its loss
    (status, message) once its run has ended, and ``time_s`` its t_k = t_0 + k·T.  A member
    that is not running is parked by the plant (its readings then mean nothing) until
    :meth:`start` begins a new run for it.

    Parameters
    ----------
    plant : the batch, at the state its members' runs start from.
    current_loop : the members' PI current loops (``controllers.batched.current``); None: the
        command is the amplifier's voltage.
    delay : the members' delay lines, with room for the longest delay (``BatchDelay``).
    """

    def __init__(self, plant: BatchPlant, current_loop: BatchCurrentLoop | None, delay: BatchDelay):
        self.plant, self.current_loop, self.delay = plant, current_loop, delay
        n = plant.n
        self.dt = plant.control_period_s
        self._command_name = "I_cmd" if current_loop is not None else "V_cmd"
        self.monitor = BatchMonitor(plant.on_post_gap_m, plant.travel_m)
        self.k = np.zeros(n, dtype=int)
        self.t0_s = np.zeros(n)
        self.running = np.zeros(n, dtype=bool)
        self.end: list[Loss | None] = [None] * n
        self.held_command = np.zeros(n)
        self.current_meas_A = np.full(n, math.nan)
        #: the members the last ``act`` stepped (running, with a finite command)
        self.stepped = np.zeros(n, dtype=bool)
        #: the state ``observe`` judged and measured (x_b [m], ẋ_b [m/s], I [A])
        self.gap_m, self.velocity_m_s, self.current_A = np.zeros(n), np.zeros(n), np.zeros(n)

    @property
    def time_s(self) -> np.ndarray:
        """t_k = t_0 + k·T of each member [s] (``LoopStepper.time_s``'s arithmetic)."""
        return self.t0_s + self.k * self.dt

    def start(self, which: np.ndarray, delays: list[int]) -> None:
        """Members ``which`` (a mask) begin runs at their plants' present states, loaded into the
        batch (``BatchPlant.load_members``), member i's command delayed by ``delays`` (one for
        each, in order): ``LoopStepper.start``."""
        plant, members = self.plant, np.flatnonzero(which).tolist()
        voltage = plant.data.ctrl[plant.actuator_index]
        held = plant.current_A if self.current_loop is not None else voltage
        self.held_command[which] = held[which]
        self.delay.load(members, [DelayLine(n, initial=float(held[i])) for i, n in zip(members, delays)])
        self.monitor.start(which, plant.gap_m)
        self.t0_s[which] = [plant.members[i].time_s for i in members]
        self.k[which] = 0
        self.running[which] = True
        self.current_meas_A[which] = math.nan
        for i in members:
            self.end[i] = None

    def stop(self, which: np.ndarray) -> None:
        """Members ``which`` (a mask) run no more, without a loss (an episode truncated)."""
        self.running &= ~which

    def lose(self, i: int, loss: Loss) -> None:
        """Member i's run ends with ``loss`` (its controller failed, say) at its present tick."""
        self.running[i] = False
        self.end[i] = loss

    def observe(self, ref_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``LoopStepper.observe`` for the running members: their status at t_k against r[k]
        [m], then the readings (y[k] [m], I_m[k] [A]) of every member (a member lost here, or
        not running, reads what its parked state gives)."""
        plant = self.plant
        self.gap_m, self.velocity_m_s, self.current_A = gap, velocity, current = (
            plant.gap_m,
            plant.velocity_m_s,
            plant.current_A,
        )
        for i, loss in self.monitor.check(self.time_s, ref_m, gap, velocity, current, self.running):
            self.lose(i, loss)
        y = plant.sensors.measure_gap_m(gap)
        self.current_meas_A = plant.sensors.measure_current_A(current)
        return y, self.current_meas_A

    def act(self, command: np.ndarray, added_A: np.ndarray | None = None) -> np.ndarray:
        """``LoopStepper.act`` for the running members: u[k] delayed (plus ``added_A``, an input
        disturbance after the delay), through the current loops, checked (a non-finite one ends
        the member's run unstepped), and one period of physics (a state MuJoCo reset ends it at
        t_k+1); returns each member's commanded voltage V[k] [V]."""
        delayed = self.delay.step(command)
        if added_A is not None:
            delayed = delayed + added_A
        loop = self.current_loop
        voltage = loop.step(delayed, self.current_meas_A) if loop is not None else delayed
        running = self.running
        finite = np.isfinite(command + voltage)
        if not finite.all():
            for i in np.flatnonzero(running & ~finite).tolist():
                lost = check_command(float(command[i]), float(voltage[i]), self._command_name)
                if lost is not None:
                    self.lose(i, lost)
        self.stepped = stepped = running.copy()
        plant = self.plant
        # the plant reads the state the period starts from itself: a member started since the
        # last observe (a reset) is not where that observe saw it
        plant.step(voltage, None if stepped.all() else stepped)
        self.k += stepped
        for i, reset in plant.resets:
            self.lose(i, reset_loss(reset))
        return voltage
