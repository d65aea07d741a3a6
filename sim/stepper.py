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
"""

from __future__ import annotations

import math

from maglev.controllers.blocks import DelayLine
from maglev.controllers.current import CurrentLoop
from maglev.sim.status import BallMonitor, Loss, RunStatus, check_command, reset_loss
from maglev.twin.plant import Plant, state_reset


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
        self._t0 = plant.time_s
        self._current_meas_A = math.nan
        self.k = 0
        self.status: RunStatus = RunStatus.OK
        self.message = ""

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
        reset = state_reset(self.plant.data)
        if reset is not None:
            self._end(reset_loss(reset))
        return applied

    def _end(self, lost: Loss) -> None:
        self.status, self.message = lost

    def _check_running(self) -> None:
        if self.status is not RunStatus.OK:
            raise RunEnded(
                f"the run ended at t = {self.time_s:g} s ({self.status.value}: {self.message}); start a new one"
            )
