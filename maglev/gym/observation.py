"""What a policy observes: the rig's measurements, their history and what the rig knows ahead.

``Observation(kind="history")`` (the default) at step k, from the last k_f frames, every
component scaled to about ±1 by the declared constants below (never running statistics, so a
policy reads the same numbers in every run and every version):

    r̃            = (r_k − T_b/2)/(T_b/2)                      reference (the travel onto ±1)
    ẽ            = (r_k − y_k)/E                               measured tracking error, E = 2 mm
    Δỹ_j         = (y_{k−j+1} − y_{k−j})/(V·T),  j = 1…k_f−1   measured gap's backward differences:
                                                               velocity in units of V = 50 mm/s
    Ĩ_j          = (I_m,k−j − I_c)/I_c,          j = 0…k_f−1   measured coil current, I_c = 1.5 A
    ũ_j          = (u_{k−j} − c_u)/h_u,          j = 1…k_f     previous commands (the action's range
                                                               onto ±1, clipped as the rig clips)
    p̃_i          = (u_{k−n_d+i−1} − c_u)/h_u,    i = 1…n_max   the commands still in the delay line,
                                                               p̃_1 reaching the loop now; 0 beyond n_d
    ñ            = n_d/n_max                                   the episode's delay (randomised delay only)
    ρ̃_j          = (r_{k+j} − r_k)/E,            j = 1…m       the reference's next m samples (servo)
    ṽ            = v_b/V                                       privileged: the TRUE gap velocity

(y measured gap, I_m measured current, r reference, u command, n_d the command delay in samples,
n_max its largest value, T the control period).  The history is the last k_f measurements and
commands mapped one-to-one (differences instead of raw gaps keep the velocity on a scale a
network sees).  The plant with its current loop has four states (x_b, ẋ_b, I, the loop's
integral) plus the n_d delayed commands; k_f = 4 frames of (y, I_m, u) determine them under the
default delay, and the delay-line block carries the rest, so the default is Markov up to the
sensor's noise.  Before the first step the frames repeat the reset's readings and the held
command.  ``privileged`` adds what no rig measures, for benchmarking only.

``Observation(kind="legacy")``: today's (y_k [m], I_m,k [A], r_k [m], u_{k−1} [A or V]) in SI
units, unscaled: one frame, not a state (a memoryless law on it is barely stable).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

#: what an observation is made of, as a type and as the tuple its check names
ObservationKind = Literal["history", "legacy"]
OBSERVATION_KINDS: tuple[ObservationKind, ...] = get_args(ObservationKind)
#: E: the tracking error (and preview) scale [m]
ERROR_SCALE_M = 2e-3
#: V: the velocity scale [m/s]
VELOCITY_SCALE_M_S = 0.05
#: I_c: the current's centre and half-range [A] (Quanser's 0–3 A)
CURRENT_SCALE_A = 1.5
#: the bound declared for the true velocity [m/s] (free fall over the 14 mm travel reaches 0.52 m/s)
MAX_VELOCITY_M_S = 10.0
MAX_FRAMES = 64
MAX_PREVIEW_SAMPLES = 10_000


@dataclass(frozen=True)
class Observation:
    """The observation's options (module docstring).

    Attributes
    ----------
    kind : ``history`` (default) or ``legacy`` (today's one frame in SI units).
    frames : k_f, the measurements and commands kept (history), in [1, 64].
    pending_commands : include the delay line's commands (history; only when a delay can occur).
    preview_samples : m, the reference's next samples (history), ≥ 0.
    privileged : add the true gap velocity (history; benchmarking only: no rig measures it).
    """

    kind: ObservationKind = "history"
    frames: int = 4
    pending_commands: bool = True
    preview_samples: int = 0
    privileged: bool = False

    def __post_init__(self):
        owner = "Observation"
        if self.kind not in OBSERVATION_KINDS:
            raise ValueError(f"{owner}.kind = {self.kind!r}: must be one of {', '.join(OBSERVATION_KINDS)}")
        for name, top in (("frames", MAX_FRAMES), ("preview_samples", MAX_PREVIEW_SAMPLES)):
            value, bottom = getattr(self, name), 1 if name == "frames" else 0
            if isinstance(value, bool) or not isinstance(value, int) or not bottom <= value <= top:
                raise ValueError(f"{owner}.{name} = {value!r}: must be a whole number in [{bottom}, {top}]")
        for name in ("pending_commands", "privileged"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{owner}.{name} = {getattr(self, name)!r}: must be true or false")
        if self.kind == "legacy" and (self.frames, self.preview_samples, self.privileged) != (4, 0, False):
            raise ValueError(f"{owner}: kind 'legacy' takes no frames, preview_samples or privileged (found {self!r})")

    @classmethod
    def parse(cls, value: object) -> Observation:
        """An ``Observation``, a table of its fields, or a name: ``history``, ``legacy``,
        ``privileged`` (the history with the true velocity)."""
        if isinstance(value, Observation):
            return value
        if isinstance(value, dict):
            return cls(**value)
        if value in OBSERVATION_KINDS:
            return cls(kind=value)
        if value == "privileged":
            return cls(privileged=True)
        raise ValueError(
            f"EnvOptions.observation = {value!r}: must be history, legacy, privileged, an Observation or a "
            "table of its fields"
        )

    def size(self, pending: int, delay_varies: bool) -> int:
        """The observation's length, with ``pending`` = n_max delay-line entries."""
        if self.kind == "legacy":
            return 4
        n = 1 + 1 + (self.frames - 1) + self.frames + self.frames + self.preview_samples + int(self.privileged)
        if self.pending_commands and pending:
            n += pending + int(delay_varies)
        return n


class HistoryObserver:
    """Builds the ``history`` observation, one step at a time (module docstring).

    Parameters
    ----------
    options : the observation's options.
    travel_m : T_b; dt : T [s]; action_limits : the command's range (u_lo, u_hi).
    max_delay_samples : n_max; delay_varies : n_d is drawn per episode (adds ñ).
    """

    def __init__(
        self,
        options: Observation,
        travel_m: float,
        dt: float,
        action_limits: tuple[float, float],
        max_delay_samples: int,
        delay_varies: bool,
    ):
        self.frames = options.frames
        self.preview = options.preview_samples
        self.privileged = options.privileged
        self.pending = max_delay_samples if options.pending_commands else 0
        self.delay_varies = delay_varies and self.pending > 0
        self._half_travel = travel_m / 2
        self._dy = VELOCITY_SCALE_M_S * dt
        low, high = action_limits
        self._uc, self._uh = (low + high) / 2, (high - low) / 2
        # the commands kept: enough for the frames and the delay line
        self._keep = max(self.frames, self.pending)

    def bounds(
        self, gap_range_m: tuple[float, float], current_range_A: tuple[float, float], travel_m: float
    ) -> tuple[list[float], list[float]]:
        """Each component's range, from the readings' (the ADC's) and the travel's."""
        y_lo, y_hi = gap_range_m
        i_lo, i_hi = ((i - CURRENT_SCALE_A) / CURRENT_SCALE_A for i in current_range_A)
        span = (y_hi - y_lo) / self._dy
        low = [-1.0, -y_hi / ERROR_SCALE_M] + [-span] * (self.frames - 1) + [i_lo] * self.frames + [-1.0] * self.frames
        high = [1.0, (travel_m - y_lo) / ERROR_SCALE_M] + [span] * (self.frames - 1) + [i_hi] * self.frames
        high += [1.0] * self.frames
        if self.pending:
            low += [-1.0] * self.pending + [0.0] * self.delay_varies
            high += [1.0] * self.pending + [1.0] * self.delay_varies
        low += [-travel_m / ERROR_SCALE_M] * self.preview + [-MAX_VELOCITY_M_S / VELOCITY_SCALE_M_S] * self.privileged
        high += [travel_m / ERROR_SCALE_M] * self.preview + [MAX_VELOCITY_M_S / VELOCITY_SCALE_M_S] * self.privileged
        return low, high

    def reset(self, y: float, current: float, command: float, delay_samples: int) -> None:
        self._y = [y] * self.frames
        self._i = [(current - CURRENT_SCALE_A) / CURRENT_SCALE_A] * self.frames
        self._u = [(command - self._uc) / self._uh] * self._keep
        self._n_d = delay_samples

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
        y, dy = self._y, self._dy
        out = [(r - self._half_travel) / self._half_travel, (r - y[0]) / ERROR_SCALE_M]
        out += [(y[j] - y[j + 1]) / dy for j in range(self.frames - 1)]
        out += self._i
        out += self._u[: self.frames]
        if self.pending:
            n_d = self._n_d
            # p_i = u_{k−n_d+i−1}: the newest n_d commands, oldest first; nothing pending beyond n_d
            out += self._u[n_d - 1 :: -1] if n_d else []
            out += [0.0] * (self.pending - n_d)
            if self.delay_varies:
                out.append(n_d / self.pending)
        if self.preview:
            last = len(reference) - 1
            out += [(reference[min(k + j, last)] - r) / ERROR_SCALE_M for j in range(1, self.preview + 1)]
        if self.privileged:
            out.append(velocity_m_s / VELOCITY_SCALE_M_S)
        return out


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
        samples (a row each), ``k`` the steps of ``rows``, one observation per row."""
        like = self.like
        y, i_m, u, n_d = self._y[rows], self._i[rows], self._u[rows], self._n_d[rows]
        last = reference.shape[1] - 1
        r = reference[rows, k]
        columns = [(r - like._half_travel) / like._half_travel, (r - y[:, 0]) / ERROR_SCALE_M]
        columns += [(y[:, j] - y[:, j + 1]) / like._dy for j in range(like.frames - 1)]
        columns += [i_m[:, j] for j in range(like.frames)]
        columns += [u[:, j] for j in range(like.frames)]
        if like.pending:
            members = np.arange(len(rows))
            for c in range(like.pending):  # p_{c+1} = u_{k−n_d+c}: the newest n_d commands, oldest first
                index = n_d - 1 - c
                columns.append(np.where(index >= 0, u[members, np.maximum(index, 0)], 0.0))
            if like.delay_varies:
                columns.append(n_d / like.pending)
        for j in range(1, like.preview + 1):
            columns.append((reference[rows, np.minimum(k + j, last)] - r) / ERROR_SCALE_M)
        if like.privileged:
            columns.append(velocity_m_s[rows] / VELOCITY_SCALE_M_S)
        return np.stack(columns, axis=1)
