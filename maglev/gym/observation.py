"""What a policy observes: the rig's measurements, their history and what the rig knows ahead.

``Observation(kind="history")`` (the default) at step k, from the last k_f frames, every
component scaled by the declared constants below (never running statistics, so a policy reads
the same numbers in every run and every version), float32:

    r̃            = (r_k − T_b/2)/(T_b/2)                      reference (the travel onto ±1)
    ẽ            = (r_k − y_k)/E                               measured tracking error, E = 2 mm
    Δỹ_j         = (y_{k−j+1} − y_{k−j})/(V·T),  j = 1…k_f−1   measured gap's backward differences:
                                                               velocity in units of V = 50 mm/s,
                                                               clipped to ±v_max/V (v_max = 1 m/s)
    Ĩ_j          = (I_m,k−j − I_c)/I_c,          j = 0…k_f−1   measured coil current, I_c = 1.5 A
    ũ_j          = (u_{k−j} − c_u)/h_u,          j = 1…k_f     previous commands (the action's range
                                                               onto ±1, clipped as the rig clips)
    p̃_s          = (u_{k−n_d+⌊s·h/T⌋} − c_u)/h_u, s = 0…S−1    the delay line on a fixed grid of the
                                                               physics step h = 1 ms: p̃_s is the
                                                               command the loop applies over
                                                               [t_k + s·h, t_k + (s+1)·h); 0 where
                                                               that is the action being chosen
    ñ            = n_d·T/τ_max                                 the episode's delay over the declared
                                                               maximum τ_max = S·h
    ρ̃_j          = (r_{k+j} − r_k)/E,            j = 1…m       the reference's next m samples (servo)
    ṽ            = v_b/V                                       privileged: the TRUE gap velocity,
                                                               clipped to ±v_max/V

(y measured gap, I_m measured current, r reference, u command, n_d the command delay in samples,
T the control period).  One layout for every option a policy may be evaluated under: the delay
block has S = τ_max/h slots whatever the episode's delay (``max_delay_ms``, 4 ms by default: a
2 ms fixed delay plus the ``declared`` randomisation's 2 ms; an environment whose delay can be
longer gets its own longest delay unless ``max_delay_ms`` is given, which then refuses it), and
every component is a physical
quantity on a rate-independent scale (a velocity, a delay in ms), so the same space, the same
bounds and the same meaning hold at 1 kHz, 500 Hz or 250 Hz, with or without a delay or a
randomisation.  At a rate other than its training rate a policy reads the same quantities,
sampled every T instead (the frames span k_f·T); how well its law holds there is what
``maglev.gym.benchmark``'s rate variant measures.

The history is the last k_f measurements and commands mapped one-to-one (differences instead
of raw gaps keep the velocity on a scale a network sees).  The plant with its current loop has
four states (x_b, ẋ_b, I, the loop's integral) plus the n_d delayed commands; k_f = 4 frames
of (y, I_m, u) determine them under the default delay, and the delay block carries the rest,
so the default is Markov up to the sensor's noise.  Before the first step the frames repeat
the reset's readings and the held command.  ``privileged`` adds what no rig measures, for
benchmarking only.

Scales and bounds: while a ball is held every component is within about ±1 (a held LQR
episode stays within ±1 in every component, ``tests/test_gym.py``); the space's bounds are
the most each can reach (the ADC's span for the readings, the travel for the reference, ±1
for the commands, v_max for a velocity), the same at every rate.

``Observation(kind="legacy")``: today's (y_k [m], I_m,k [A], r_k [m], u_{k−1} [A or V]) in SI
units, unscaled, float64: one frame, not a state (a memoryless law on it is barely stable).
"""

from __future__ import annotations

from typing import Annotated, Literal, Self, get_args

import numpy as np
from pydantic import Field, field_validator, model_validator

from maglev.request import FieldError, Flag, Request, StrictNumber, WholeNumber
from maglev.sim.fields import MAX_DELAY_MS, physics_step_s, whole_samples
from maglev.twin.plant import steps_per_period

#: what an observation is made of, as a type and as the tuple its check names
ObservationKind = Literal["history", "legacy"]
OBSERVATION_KINDS: tuple[ObservationKind, ...] = get_args(ObservationKind)
#: E: the tracking error (and preview) scale [m]
ERROR_SCALE_M = 2e-3
#: V: the velocity scale [m/s]
VELOCITY_SCALE_M_S = 0.05
#: I_c: the current's centre and half-range [A] (Quanser's 0–3 A)
CURRENT_SCALE_A = 1.5
#: v_max: the bound of a velocity component [m/s], beyond which it is clipped (free fall over the
#: 14 mm travel reaches 0.52 m/s; a one-sample difference beyond 1 m/s is a ball being lost)
MAX_VELOCITY_M_S = 1.0
#: τ_max's default [ms]: the benchmark's 2 ms delay plus the ``declared`` randomisation's 2 ms
DEFAULT_MAX_DELAY_MS = 4.0
MAX_FRAMES = 64
MAX_PREVIEW_SAMPLES = 10_000


class Observation(Request):
    """The observation's options (module docstring).

    Attributes
    ----------
    kind : ``history`` (default) or ``legacy`` (today's one frame in SI units).
    frames : k_f, the measurements and commands kept (history), in [1, 64].
    pending_commands : include the delay block, S slots and ñ (history).
    max_delay_ms : τ_max, the longest command delay the layout holds [ms], a whole number of
        physics steps (history with ``pending_commands``); an environment whose delay can
        exceed it is refused.  None (the default): 4 ms, or the environment's longest delay
        where that is longer (``EnvOptions`` settles it).
    preview_samples : m, the reference's next samples (history), ≥ 0.
    privileged : add the true gap velocity (history; benchmarking only: no rig measures it).
    """

    kind: ObservationKind = "history"
    frames: Annotated[WholeNumber, Field(ge=1, le=MAX_FRAMES)] = 4
    pending_commands: Flag = True
    preview_samples: Annotated[WholeNumber, Field(ge=0, le=MAX_PREVIEW_SAMPLES)] = 0
    privileged: Flag = False
    max_delay_ms: Annotated[StrictNumber, Field(ge=0, le=MAX_DELAY_MS)] | None = None

    @field_validator("max_delay_ms")
    @classmethod
    def _whole_steps(cls, tau: float | None) -> float | None:
        step = physics_step_s()
        if tau is not None and not whole_samples(tau * 1e-3, step):
            raise FieldError("max_delay_ms", f"must be a whole number of {step * 1e3:g} ms physics steps", tau)
        return tau

    @model_validator(mode="after")
    def _legacy_alone(self) -> Self:
        if self.kind == "legacy" and (self.frames, self.preview_samples, self.privileged) != (4, 0, False):
            raise FieldError("kind", "'legacy' takes no frames, preview_samples or privileged", self.kind)
        return self

    @classmethod
    def parse(cls, value: object) -> Observation:
        """An ``Observation``, a table of its fields, or a name: ``history``, ``legacy``,
        ``privileged`` (the history with the true velocity)."""
        if isinstance(value, Observation):
            return value
        if isinstance(value, dict):
            return cls(**value)
        if isinstance(value, str) and value in OBSERVATION_KINDS:
            return cls(kind=value)
        if value == "privileged":
            return cls(privileged=True)
        raise FieldError(
            "observation", "must be history, legacy, privileged, an Observation or a table of its fields", value
        )

    @property
    def delay_slots(self) -> int:
        """S = τ_max/h, the delay block's slots (0 without ``pending_commands``)."""
        if self.kind == "legacy" or not self.pending_commands:
            return 0
        return round(self.delay_ms * 1e-3 / physics_step_s())

    @property
    def delay_ms(self) -> float:
        """τ_max [ms]: ``max_delay_ms``, or 4 ms where it is not settled."""
        return DEFAULT_MAX_DELAY_MS if self.max_delay_ms is None else self.max_delay_ms

    @property
    def size(self) -> int:
        """The observation's length: the same for every rate, delay and randomisation."""
        if self.kind == "legacy":
            return 4
        slots = self.delay_slots
        return 2 + (self.frames - 1) + 2 * self.frames + slots + int(slots > 0) + self.preview_samples + self.privileged


class HistoryObserver:
    """Builds the ``history`` observation, one step at a time (module docstring).

    Parameters
    ----------
    options : the observation's options.
    travel_m : T_b; dt : T [s]; action_limits : the command's range (u_lo, u_hi).
    """

    def __init__(self, options: Observation, travel_m: float, dt: float, action_limits: tuple[float, float]):
        self.frames = options.frames
        self.preview = options.preview_samples
        self.privileged = options.privileged
        self.slots = options.delay_slots
        #: physics steps per control period: a sample of the delay line spans this many slots
        self.steps_per_sample = steps_per_period(dt, physics_step_s())
        self._half_travel = travel_m / 2
        self._dy = VELOCITY_SCALE_M_S * dt
        self._v_max = MAX_VELOCITY_M_S / VELOCITY_SCALE_M_S
        low, high = action_limits
        self._uc, self._uh = (low + high) / 2, (high - low) / 2
        # the commands kept: enough for the frames and the longest delay the slots hold
        self._keep = max(self.frames, self.slots // self.steps_per_sample)

    def bounds(
        self, gap_range_m: tuple[float, float], current_range_A: tuple[float, float], travel_m: float
    ) -> tuple[list[float], list[float]]:
        """Each component's range, from the readings' (the ADC's) and the travel's: the same at
        every rate, delay and randomisation."""
        y_lo, y_hi = gap_range_m
        i_lo, i_hi = ((i - CURRENT_SCALE_A) / CURRENT_SCALE_A for i in current_range_A)
        v = self._v_max
        low = [-1.0, -y_hi / ERROR_SCALE_M] + [-v] * (self.frames - 1) + [i_lo] * self.frames + [-1.0] * self.frames
        high = [1.0, (travel_m - y_lo) / ERROR_SCALE_M] + [v] * (self.frames - 1) + [i_hi] * self.frames
        high += [1.0] * self.frames
        if self.slots:
            low += [-1.0] * self.slots + [0.0]
            high += [1.0] * self.slots + [1.0]
        low += [-travel_m / ERROR_SCALE_M] * self.preview + [-v] * self.privileged
        high += [travel_m / ERROR_SCALE_M] * self.preview + [v] * self.privileged
        return low, high

    def reset(self, y: float, current: float, command: float, delay_samples: int) -> None:
        """A new episode at its first readings, the held command and its delay n_d [samples]
        (``n_d·T ≤ τ_max``: ``EnvOptions`` refuses a longer one)."""
        self._y = [y] * self.frames
        self._i = [(current - CURRENT_SCALE_A) / CURRENT_SCALE_A] * self.frames
        self._u = [(command - self._uc) / self._uh] * self._keep
        self._n_d = delay_samples
        # slot s holds u_{k−n_d+⌊s/n⌋} = _u[n_d − 1 − ⌊s/n⌋] (newest first), or nothing (−1)
        n = self.steps_per_sample
        self._slot_index = [delay_samples - 1 - s // n if s // n < delay_samples else -1 for s in range(self.slots)]

    def push(self, y: float, current: float, command: float) -> None:
        """A step: the command u_{k−1} just sent, then the readings y_k, I_m,k."""
        self._y.insert(0, y)
        self._y.pop()
        self._i.insert(0, (current - CURRENT_SCALE_A) / CURRENT_SCALE_A)
        self._i.pop()
        self._u.insert(0, (command - self._uc) / self._uh)
        self._u.pop()

    def observe(self, reference: list[float], k: int, velocity_m_s: float) -> list[float]:
        """The observation at step k (``reference`` the episode's samples r_0, r_1, …)."""
        r = reference[k]
        y, dy, v = self._y, self._dy, self._v_max
        out = [(r - self._half_travel) / self._half_travel, (r - y[0]) / ERROR_SCALE_M]
        out += [_clip((y[j] - y[j + 1]) / dy, v) for j in range(self.frames - 1)]
        out += self._i
        out += self._u[: self.frames]
        if self.slots:
            u = self._u
            out += [u[i] if i >= 0 else 0.0 for i in self._slot_index]
            out.append(self._n_d * self.steps_per_sample / self.slots)
        if self.preview:
            last = len(reference) - 1
            out += [(reference[min(k + j, last)] - r) / ERROR_SCALE_M for j in range(1, self.preview + 1)]
        if self.privileged:
            out.append(_clip(velocity_m_s / VELOCITY_SCALE_M_S, v))
        return out


def _clip(value: float, bound: float) -> float:
    """value within ±bound (NaN stays NaN, as ``np.clip`` leaves it)."""
    return bound if value > bound else -bound if value < -bound else value


class BatchHistory:
    """``HistoryObserver``'s frames and observation over N members at once, element-wise in the
    same arithmetic, so member i's observation equals its own observer's bit for bit.

    ``load(i, observer)`` takes member i's frames from its (just reset) observer; ``push``
    and ``observe`` are ``HistoryObserver``'s over the members a mask selects."""

    def __init__(self, like: HistoryObserver, n: int):
        self.like, self.n = like, n
        self._y = np.zeros((n, like.frames))
        self._i = np.zeros((n, like.frames))
        self._u = np.zeros((n, like._keep))
        self._n_d = np.zeros(n, dtype=int)

    def load(self, i: int, observer: HistoryObserver) -> None:
        self._y[i], self._i[i], self._u[i], self._n_d[i] = observer._y, observer._i, observer._u, observer._n_d

    def push(self, rows: np.ndarray, y: np.ndarray, current: np.ndarray, command: np.ndarray) -> None:
        """``HistoryObserver.push`` for members ``rows`` (indices), the readings given per member."""
        like = self.like
        for frames, value in (
            (self._y, y[rows]),
            (self._i, (current[rows] - CURRENT_SCALE_A) / CURRENT_SCALE_A),
            (self._u, (command[rows] - like._uc) / like._uh),
        ):
            frames[rows, 1:] = frames[rows, :-1]
            frames[rows, 0] = value

    def observe(self, rows: np.ndarray, reference: np.ndarray, k: np.ndarray, velocity_m_s: np.ndarray) -> np.ndarray:
        """``HistoryObserver.observe`` for members ``rows``: ``reference`` every member's episode
        samples (a row each), ``k`` the steps of ``rows``, one observation per row (its parts
        as blocks of columns, each in the observer's arithmetic)."""
        like = self.like
        v, frames = like._v_max, like.frames
        y, u, n_d = self._y[rows], self._u[rows], self._n_d[rows]
        r = reference[rows, k]
        blocks = [
            ((r - like._half_travel) / like._half_travel)[:, None],
            ((r - y[:, 0]) / ERROR_SCALE_M)[:, None],
            np.clip((y[:, :-1] - y[:, 1:]) / like._dy, -v, v),
            self._i[rows],
            u[:, :frames],
        ]
        if like.slots:  # slot s: u_{k−n_d+⌊s/n⌋}, or nothing beyond the delay
            index = n_d[:, None] - 1 - (np.arange(like.slots) // like.steps_per_sample)[None, :]
            blocks.append(np.where(index >= 0, np.take_along_axis(u, np.maximum(index, 0), axis=1), 0.0))
            blocks.append((n_d * like.steps_per_sample / like.slots)[:, None])
        if like.preview:
            ahead = np.minimum(k[:, None] + np.arange(1, like.preview + 1), reference.shape[1] - 1)
            blocks.append((reference[rows[:, None], ahead] - r[:, None]) / ERROR_SCALE_M)
        if like.privileged:
            blocks.append(np.clip(velocity_m_s[rows] / VELOCITY_SCALE_M_S, -v, v)[:, None])
        return np.concatenate(blocks, axis=1)
