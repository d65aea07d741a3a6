"""When the ball is lost: the run loop's status rules, one tick at a time (their one implementation).

At the start of tick k, at t_k, from the state (x_b, ẋ_b, I) and the reference r[k], with the
ball on the post meaning x_b ≥ T_b − ``twin.params.POST_TOLERANCE_M`` (``Plant.on_post``):

    x_b, ẋ_b or I not finite       → diverged
    x_b ≤ 0                        → hit_magnet        (``Plant.touching_magnet``)
    on the post, r < T_b − 1 mm    → ball_dropped, if the ball had been airborne, or if it
                                     has not lifted off within 1 s of the reference leaving
    otherwise                      → levitating (or resting on the post while r asks for it)

and once the command of tick k is known:

    I_cmd or V not finite          → diverged

and once the physics has run over [t_k, t_k+1):

    MuJoCo reset the state         → diverged at t_k+1   (``twin.plant.state_reset``: a state
                                                          it could not integrate)

A ball that starts on the post is not lost: it may rest there while the reference stays
within 1 mm of the post, and for 1 s after the reference has left it (the time to lift off).
A ball that has once been airborne and lands on the post again has dropped.
``sim.loop.simulate`` and ``sim.stepper.LoopStepper`` both judge a run by these rules;
``BatchMonitor`` is their array form, over N members at once (``sim.stepper.BatchStepper``).  A
run's outcome is a ``RunStatus``: ``ok``, a loss (named by the plant's own state,
``twin.PlantStatus``), the controller failing (``controller_error``, ``no_controller``), or the run cut short
(``stopped``).
"""

from __future__ import annotations

import enum
import math

import numpy as np

from maglev.twin.plant import Plant, PlantStatus, reset_text


class RunStatus(enum.StrEnum):
    """How a run ended: the ball kept (``ok``), lost (and how: the plant's own states), or the
    controller failing or missing.  Its value is the text ``metrics.json`` and sweep rows hold:
    ``RunStatus(row["status"]).ok`` reads one back."""

    OK = "ok"
    BALL_DROPPED = PlantStatus.BALL_DROPPED.value
    HIT_MAGNET = PlantStatus.HIT_MAGNET.value
    DIVERGED = PlantStatus.DIVERGED.value
    CONTROLLER_ERROR = "controller_error"
    NO_CONTROLLER = "no_controller"  # a remote controller never announced itself, or went silent
    STOPPED = "stopped"  # cut short by SIGINT/SIGTERM (maglev serve): the trace up to then
    ERROR = "error"  # the run itself raised (a sweep's point that did not run)

    @property
    def ok(self) -> bool:
        """The run ended with the ball kept and the controller answering."""
        return self is RunStatus.OK

    @property
    def lost(self) -> bool:
        """The ball was lost: it dropped, struck the magnet or the state diverged."""
        return self in _LOST


_LOST = frozenset({RunStatus.BALL_DROPPED, RunStatus.HIT_MAGNET, RunStatus.DIVERGED})

#: A ball on the post while the reference is this far above it is not levitating [m].
DROP_MARGIN_M = 1e-3
#: How long a ball may stay on the post after the reference has left it, before the run
#: reports that it never lifted off [s].
LIFT_TIMEOUT_S = 1.0

#: A lost ball: its status and a sentence that says how.
Loss = tuple[RunStatus, str]

_NON_FINITE_STATE: Loss = (RunStatus.DIVERGED, "non-finite plant state")
_STRUCK: Loss = (RunStatus.HIT_MAGNET, "the ball struck the magnet face")
_FELL: Loss = (RunStatus.BALL_DROPPED, "the ball fell back onto the post")
_NO_LIFT: Loss = (RunStatus.BALL_DROPPED, f"the ball did not lift off within {LIFT_TIMEOUT_S:g} s")


class BallMonitor:
    """The status rules above, for one run from the plant's present state.

    ``check`` is called once per tick, in order; it keeps the two facts the rules need from
    earlier ticks: whether the ball has been airborne, and when the reference first asked it
    to leave the post.
    """

    __slots__ = ("on_post_gap_m", "lift_ref_m", "airborne", "lift_requested_s")

    def __init__(self, plant: Plant):
        self.start(plant.gap_m, plant.on_post_gap_m, plant.params.travel_m)

    def start(self, gap_m: float, on_post_gap_m: float, travel_m: float) -> None:
        """A run from ``gap_m``, on a plant whose post begins at ``on_post_gap_m`` [m] and whose
        travel is ``travel_m`` [m] (``__init__`` with the plant's own)."""
        self.on_post_gap_m = on_post_gap_m
        self.lift_ref_m = travel_m - DROP_MARGIN_M
        self.airborne = gap_m < on_post_gap_m
        self.lift_requested_s: float | None = None

    def check(self, t_s: float, ref_m: float, gap_m: float, velocity_m_s: float, current_A: float) -> Loss | None:
        """The loss the state at ``t_s`` shows, or None while the ball is not lost."""
        isfinite = math.isfinite
        if not (isfinite(gap_m) and isfinite(velocity_m_s) and isfinite(current_A)):
            return _NON_FINITE_STATE
        if gap_m <= 0.0:
            return _STRUCK
        if gap_m >= self.on_post_gap_m:
            if ref_m < self.lift_ref_m:
                if self.lift_requested_s is None:
                    self.lift_requested_s = t_s
                if self.airborne:
                    return _FELL
                if t_s - self.lift_requested_s > LIFT_TIMEOUT_S:
                    return _NO_LIFT
            return None
        self.airborne = True
        return None


class BatchMonitor:
    """The rules above over N members: member i is judged by its own ``BallMonitor``, exactly
    as its single run is, wherever its ball is not certainly levitating (a finite state
    strictly between the magnet face and the post, airborne before: none of the rules can
    fire).  That screen is one array expression a tick, so a batch of levitating balls costs
    no member's look."""

    def __init__(self, on_post_gap_m: np.ndarray, travel_m: np.ndarray):
        self.on_post_gap_m = np.asarray(on_post_gap_m, dtype=float)
        self.travel_m = np.asarray(travel_m, dtype=float)
        self.airborne = np.zeros(self.on_post_gap_m.size, dtype=bool)
        self.monitors = [BallMonitor.__new__(BallMonitor) for _ in range(self.on_post_gap_m.size)]

    def start(self, which: np.ndarray, gap_m: np.ndarray) -> None:
        """Members ``which`` (a mask) start a run at ``gap_m`` (``BallMonitor.start``)."""
        for i in np.flatnonzero(which).tolist():
            monitor = self.monitors[i]
            monitor.start(float(gap_m[i]), float(self.on_post_gap_m[i]), float(self.travel_m[i]))
            self.airborne[i] = monitor.airborne

    def check(
        self, t_s, ref_m: np.ndarray, gap_m: np.ndarray, velocity_m_s: np.ndarray, current_A: np.ndarray, running
    ) -> list[tuple[int, Loss]]:
        """The losses the members ``running`` (a mask) show at ``t_s`` (one time, or one a
        member), as (member, loss), in the members' order."""
        flying = np.isfinite(velocity_m_s + current_A) & (gap_m > 0.0) & (gap_m < self.on_post_gap_m) & self.airborne
        look = np.flatnonzero(running & ~flying).tolist()
        if not look:
            return []
        times = np.broadcast_to(np.asarray(t_s, dtype=float), gap_m.shape)
        losses = []
        for i in look:
            monitor = self.monitors[i]
            loss = monitor.check(
                float(times[i]), float(ref_m[i]), float(gap_m[i]), float(velocity_m_s[i]), float(current_A[i])
            )
            self.airborne[i] = monitor.airborne
            if loss is not None:
                losses.append((i, loss))
        return losses


def check_command(command: float, voltage_V: float, name: str = "I_cmd") -> Loss | None:
    """Diverged if the tick's command (``name``: a current command I_cmd [A], or a voltage
    command V_cmd [V]) or the voltage it asks of the amplifier is not finite; None otherwise."""
    if math.isfinite(command) and math.isfinite(voltage_V):
        return None
    return RunStatus.DIVERGED, f"non-finite command ({name} = {command}, V = {voltage_V})"


def reset_loss(reset: tuple[int, int]) -> Loss:
    """Diverged: MuJoCo reset the state within the period (``twin.plant.state_reset``'s
    (warning, index)), in MuJoCo's words."""
    return RunStatus.DIVERGED, f"MuJoCo reset the simulation: {reset_text(*reset)}"
