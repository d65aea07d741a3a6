"""A position controller in another process, as the run loop sees it: ``dt``, ``reset``, ``step``.

Tick k (``step``, called by ``sim.loop.simulate`` like any controller's):

    send    (k, t_k, r[k], y[k], I_m[k])                 I_m: the plant's current sensor, at t_k
    wait    for the reply (k, u)
              real time (k ≥ 1): until t_send + deadline; nothing is re-sent
              lock-step, and tick 0 in real time: re-sending the observation after
                RETRANSMIT_FIRST_S of silence, then after twice as long each time up to
                RETRANSMIT_MAX_S, until the reply comes or ``timeout_s`` has passed
    I_cmd[k] = u                    if it came in time and u is finite
             = I_cmd[k − 1]         real time, no reply by the deadline: held, as a DAQ's output holds
             = NaN                  u not finite (the loop's controller_error, as in-process), or the
                                    wait ended by a stop request or a lost controller (``ended``
                                    says which: the run ends at that tick, which is not recorded)

The reply's command is applied over [t_k, t_k+1), as an in-process controller's is: a
controller that answers within its budget is, to the plant, a controller that computed
instantly (``docs/sil.md``, timing model).  Tick 0 is the handshake: in real time too it waits
for its reply (re-sent as in lock-step), and the real-time schedule starts when it arrives, so a
client's first (slowest) step never misses a deadline.  The controller is *lost* when a tick
has waited ``timeout_s`` for its reply (lock-step, tick 0), or when no valid reply has come for
``timeout_s`` (real time); ``lost_at_s`` is then the simulated time of that tick.

Counters (``docs/sil.md``): ticks = replied + held + (1 if the run ended at an unanswered tick),
held = deadline_misses.
"""

from __future__ import annotations

import math
import time
from array import array

from maglev.sil.link import TwinEndpoint
from maglev.sil.protocol import START_SEQ, DatagramVerdict, TickMessage, encode_observation

#: lock-step: the first re-send of an unanswered observation after this long; the interval
#: doubles up to RETRANSMIT_MAX_S [s]
RETRANSMIT_FIRST_S = 0.05
RETRANSMIT_MAX_S = 1.0


class RemoteController:
    """The remote side of the loop, reached through ``endpoint`` (module docstring).

    Parameters
    ----------
    endpoint : the twin's socket, its controller already announced.
    plant : the run's ``twin.Plant`` (its control period, its current and current sensor).
    first_reference_m : r[0], sent with START.
    budget_s : real time: how long after sending an observation its reply may arrive [s].
    timeout_s : the silence after which the controller is lost [s] (module docstring).
    clock : the real-time schedule (``pacing.TickClock``), started when tick 0's reply arrives;
        None in lock-step.
    stop : a ``stop.StopRequest``: a wait ends at once when it is requested.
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
        self._budget_s = budget_s
        self._budget_ns = round(budget_s * 1e9)
        self._timeout_ns = round(timeout_s * 1e9)
        self._clock = clock
        self._stop = stop
        self.command_A = plant.current_A
        self.seq = 0  # ticks sent
        self.replied = 0  # ticks whose reply was accepted
        self.deadline_misses = 0  # real time: ticks without a reply by their deadline (their command held)
        self.retransmissions = 0  # observations sent again (lock-step, tick 0)
        self.answered = bytearray()  # answered[k]: tick k's reply was accepted
        self.sent_ns = array("q")  # sent_ns[k]: when tick k's observation was first sent [ns, monotonic]
        self.rtt_ns = array("q")  # first send → arrival of each accepted reply
        self.ended: str | None = None  # "stopped", "lost" or "non_finite": why the last tick has no command
        self.non_finite_command: float | None = None
        self.lost_at_s: float | None = None
        self._last_valid_ns = time.monotonic_ns()

    @property
    def lost(self) -> bool:
        return self.lost_at_s is not None

    @property
    def held(self) -> int:
        """Ticks whose command was held (the real-time deadline misses)."""
        return self.deadline_misses

    def reset(self, initial_gap_m: float | None = None) -> None:
        """Send START: the controller resets itself at rest at ``initial_gap_m`` (default: the
        plant's gap now), as ``sim.runner.prepare`` resets an in-process controller.  The same
        START answers the controller's later announcements."""
        gap = self._plant.gap_m if initial_gap_m is None else initial_gap_m
        current = self._measure_current(self._plant.current_A)
        start = TickMessage(START_SEQ, self._plant.time_s, self._first_reference_m, gap, current)
        budget_s = self._budget_s if self._clock is not None else self._timeout_ns * 1e-9
        self._endpoint.set_start(start, self.dt, budget_s, self._clock is not None)
        self._endpoint.send(self._endpoint.start_datagram())
        self._last_valid_ns = time.monotonic_ns()

    def step(self, t_s: float, ref_m: float, gap_meas_m: float) -> float:
        """The remote controller's command for tick ``seq`` [A], the last one held, or NaN (module docstring)."""
        seq = self.seq
        self.seq += 1
        self.answered.append(0)
        current = self._measure_current(self._plant.current_A)
        observation = TickMessage(seq, t_s, ref_m, gap_meas_m, current)
        sent_ns = self._send(observation)
        self.sent_ns.append(sent_ns)
        if self._clock is None or seq == 0:
            verdict, command, arrival_ns = self._await_retransmitting(seq, observation, sent_ns)
        else:
            deadline_ns = sent_ns + self._budget_ns
            verdict, command, arrival_ns = self._endpoint.await_reply(seq, deadline_ns, self.answered, stop=self._stop)
        if verdict is DatagramVerdict.ACCEPTED:
            if seq == 0 and self._clock is not None:
                self._clock.start()
            self.command_A = command
            self.replied += 1
            self.answered[seq] = 1
            self.rtt_ns.append(arrival_ns - sent_ns)
            self._last_valid_ns = arrival_ns
            return command
        if verdict is DatagramVerdict.NON_FINITE:
            self.ended, self.non_finite_command = "non_finite", command
            return command  # the loop ends the run: controller_error, as for an in-process controller
        if self._stop is not None and self._stop.requested:
            self.ended = "stopped"
            return math.nan
        if self._clock is None or seq == 0 or time.monotonic_ns() - self._last_valid_ns >= self._timeout_ns:
            self.ended, self.lost_at_s = "lost", t_s
            return math.nan
        self.deadline_misses += 1
        return self.command_A

    def _send(self, observation: TickMessage) -> int:
        """Send an observation in the controller's protocol (which its announcements may still
        raise before tick 0's reply: ``link``); when it was sent [ns, monotonic]."""
        return self._endpoint.send(encode_observation(*observation, version=self._endpoint.peer_version))

    def _await_retransmitting(
        self, seq: int, observation: TickMessage, sent_ns: int
    ) -> tuple[DatagramVerdict | None, float, int]:
        """Wait for tick ``seq``'s reply up to the timeout, re-sending its observation with a
        bounded exponential backoff (module docstring)."""
        give_up_ns = sent_ns + self._timeout_ns
        interval_ns = round(RETRANSMIT_FIRST_S * 1e9)
        resend_ns = sent_ns + interval_ns
        while True:
            wait_until = min(resend_ns, give_up_ns)
            verdict, command, arrival_ns = self._endpoint.await_reply(
                seq, wait_until, self.answered, in_time_ns=give_up_ns, stop=self._stop
            )
            if verdict is not None or (self._stop is not None and self._stop.requested):
                return verdict, command, arrival_ns
            now = time.monotonic_ns()
            if now >= give_up_ns:
                return None, math.nan, 0
            if now >= resend_ns:
                self._send(observation)
                self.retransmissions += 1
                interval_ns = min(2 * interval_ns, round(RETRANSMIT_MAX_S * 1e9))
                resend_ns = now + interval_ns
