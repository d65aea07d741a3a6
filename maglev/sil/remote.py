"""A position controller in another process, as the run loop sees it: ``dt``, ``reset``, ``step``.

Tick k (``step``, called by ``sim.loop.simulate`` like any controller's):

    send    (k, t_k, r[k], y[k], I_m[k])                 I_m: the plant's current sensor, at t_k
    wait    for the reply (k, u) until t_send + budget   (budget: the deadline, or in lock-step the timeout)
    I_cmd[k] = u                    if it came in time and u is finite
             = I_cmd[k − 1]         otherwise (held, as a DAQ's output holds; I_cmd[−1] = I(t_0))

The reply's command is applied over [t_k, t_k+1), as an in-process controller's is: a
controller that answers within its budget is, to the plant, a controller that computed
instantly (``docs/sil.md``, timing model).  The controller is *lost* when no valid reply has
come for ``timeout_s``: ``lost_at_s`` is then the simulated time it was noticed at.
"""

from __future__ import annotations

import time
from array import array

from maglev.sil.link import TwinEndpoint
from maglev.sil.protocol import START_SEQ, Verdict, encode_observation


class RemoteController:
    """The remote side of the loop, reached through ``endpoint`` (module docstring).

    Parameters
    ----------
    endpoint : the twin's socket, its controller already announced.
    plant : the run's ``twin.Plant`` (its control period, its current and current sensor).
    first_reference_m : r[0], sent with START.
    budget_s : how long after sending an observation its reply may arrive [s].
    timeout_s : no valid reply for this long and the controller is lost [s].
    clock : the real-time schedule (``pacing.TickClock``), started as tick 0 is sent; None in lock-step.
    stop : a ``stop.StopRequest``: a wait ends early when it is requested.
    """

    def __init__(
        self,
        endpoint: TwinEndpoint,
        plant,
        first_reference_m: float,
        budget_s: float,
        timeout_s: float,
        clock=None,
        stop=None,
    ):
        self.dt = plant.control_period_s
        self._endpoint = endpoint
        self._plant = plant
        self._measure_current = plant.current_sensor.measure
        self._first_reference_m = first_reference_m
        self._budget_ns = round(budget_s * 1e9)
        self._timeout_ns = round(timeout_s * 1e9)
        self._clock = clock
        self._stop = stop
        self.command_A = plant.current_A
        self.seq = 0
        self.deadline_misses = 0  # ticks without a reply by their deadline
        self.held = 0  # ticks whose command was held: the misses and the rejected non-finite replies
        self.rtt_ns = array("q")  # send → arrival of each accepted reply
        self.lost_at_s: float | None = None
        self._last_valid_ns = time.time_ns()

    @property
    def lost(self) -> bool:
        return self.lost_at_s is not None

    def reset(self, initial_gap_m: float | None = None) -> None:
        """Send START: the controller resets itself at rest at ``initial_gap_m`` (default: the
        plant's gap now), as ``sim.runner.prepare`` resets an in-process controller."""
        gap = self._plant.gap_m if initial_gap_m is None else initial_gap_m
        current = self._measure_current(self._plant.current_A)
        self._endpoint.send(encode_observation(START_SEQ, self._plant.time_s, self._first_reference_m, gap, current))
        self._last_valid_ns = time.time_ns()

    def step(self, t_s: float, ref_m: float, gap_meas_m: float) -> float:
        """The remote controller's command for tick ``seq`` [A], or the last one held."""
        seq = self.seq
        self.seq += 1
        if seq == 0 and self._clock is not None:
            self._clock.start()
        current = self._measure_current(self._plant.current_A)
        sent_ns = self._endpoint.send(encode_observation(seq, t_s, ref_m, gap_meas_m, current))
        verdict, command, arrival_ns = self._endpoint.await_reply(seq, sent_ns + self._budget_ns, self._stop)
        if verdict is Verdict.ACCEPTED:
            self.command_A = command
            self.rtt_ns.append(arrival_ns - sent_ns)
            self._last_valid_ns = arrival_ns
            return command
        self.held += 1
        stopping = self._stop is not None and self._stop.requested
        if verdict is None and not stopping:
            self.deadline_misses += 1
        if time.time_ns() - self._last_valid_ns >= self._timeout_ns:
            self.lost_at_s = t_s
        return self.command_A
