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
        self.on_post_gap_m = plant.on_post_gap_m
        self.lift_ref_m = plant.params.travel_m - DROP_MARGIN_M
        self.airborne = plant.gap_m < self.on_post_gap_m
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
    """``BallMonitor`` over N members, member i judged by the rules above exactly as its own
    monitor would be.  A member certainly levitating (a finite state strictly between the
    magnet face and the post, airborne before) needs no look: only the others are judged, in
    arrays."""

    def __init__(self, on_post_gap_m: np.ndarray, travel_m: np.ndarray):
        self.on_post_gap_m = np.asarray(on_post_gap_m, dtype=float)
        self.lift_ref_m = np.asarray(travel_m, dtype=float) - DROP_MARGIN_M
        self.airborne = np.zeros(self.on_post_gap_m.size, dtype=bool)
        self.lift_requested_s = np.full(self.on_post_gap_m.size, math.nan)  # NaN: not yet asked to leave

    def start(self, which: np.ndarray, gap_m: np.ndarray) -> None:
        """Members ``which`` (a mask) start a run at ``gap_m`` (``BallMonitor.__init__``)."""
        self.airborne[which] = gap_m[which] < self.on_post_gap_m[which]
        self.lift_requested_s[which] = math.nan

    def check(
        self, t_s, ref_m: np.ndarray, gap_m: np.ndarray, velocity_m_s: np.ndarray, current_A: np.ndarray, running
    ) -> list[tuple[int, Loss]]:
        """The losses the members ``running`` (a mask) show at ``t_s`` (one time, or one a
        member), as (member, loss), in the members' order."""
        flying = np.isfinite(velocity_m_s + current_A) & (gap_m > 0.0) & (gap_m < self.on_post_gap_m) & self.airborne
        look = running & ~flying
        if not look.any():
            return []
        finite = np.isfinite(gap_m) & np.isfinite(velocity_m_s) & np.isfinite(current_A)
        struck = finite & (gap_m <= 0.0)
        post = finite & ~struck & (gap_m >= self.on_post_gap_m)
        asked = look & post & (ref_m < self.lift_ref_m)
        t = np.broadcast_to(np.asarray(t_s, dtype=float), gap_m.shape)
        first = asked & np.isnan(self.lift_requested_s)
        self.lift_requested_s[first] = t[first]
        fell = asked & self.airborne
        with np.errstate(invalid="ignore"):
            no_lift = asked & ~self.airborne & (t - self.lift_requested_s > LIFT_TIMEOUT_S)
        self.airborne |= look & finite & ~struck & ~post
        losses = []
        for i in np.flatnonzero(look & (~finite | struck | fell | no_lift)).tolist():
            if not finite[i]:
                losses.append((i, _NON_FINITE_STATE))
            else:
                losses.append((i, _STRUCK if struck[i] else _FELL if fell[i] else _NO_LIFT))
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
