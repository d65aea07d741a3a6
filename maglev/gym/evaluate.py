"""Policies on the same episodes: a rollout per seed, and its summary.

A policy is a callable from the observation to the action, with an optional
``reset(observation)`` called at each episode's start (``ControllerPolicy`` has one; a
learned policy, a zero or a random one need not).  The same seed gives every policy the same
set-point, start, plant draw and sensor noise.

An episode's score is its return per step of the whole episode, R/N: the sum of its rewards
over N = round(episode_s·rate_hz), the steps it would have run had the ball been held, so a
ball lost early scores less than one held (``Episode.return_per_step``; ``docs/gym.md``'s
tables are these).  An episode is *held* when it ran to its truncation with the ball up and
ended within 0.5 mm of its reference over its last second (a ball parked 2 mm off is not held).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

Policy = Callable[[np.ndarray], Any]
#: the window at an episode's end over which ``Episode.final_max_abs_error_mm`` is taken [s]
FINAL_WINDOW_S = 1.0
#: a held episode ends within this distance of its reference over its last FINAL_WINDOW_S [mm]
HELD_BAND_MM = 0.5


@dataclass(frozen=True)
class Episode:
    """One episode's outcome.

    Attributes
    ----------
    seed : the seed the episode was reset with.
    episode_return : Σ r_k, the sum of the rewards.
    steps : how many steps it ran.
    terminated, truncated : how it ended (the ball lost; the episode's length reached).
    status : the twin's last status (``ok``, ``ball_dropped``, ``hit_magnet``, ``diverged``).
    mean_abs_error_mm : mean |r − x_b| over the steps, on the true gap [mm].
    episode_steps : N, the episode's full length (``EnvOptions.episode_steps``).
    final_max_abs_error_mm : max |r − x_b| over the episode's last ``FINAL_WINDOW_S`` [mm]
        (the last steps it ran; NaN for an episode that ran none).
    """

    seed: int | None
    episode_return: float
    steps: int
    terminated: bool
    truncated: bool
    status: str
    mean_abs_error_mm: float
    episode_steps: int
    final_max_abs_error_mm: float = math.nan

    @property
    def return_per_step(self) -> float:
        """R/N: the return over the whole episode's steps, lived or not (module docstring)."""
        return self.episode_return / self.episode_steps

    @property
    def held(self) -> bool:
        """The episode ran to its truncation with the ball up, ending within ``HELD_BAND_MM``
        (0.5 mm) of its reference over its last ``FINAL_WINDOW_S`` (1 s)."""
        return (
            self.truncated
            and not self.terminated
            and self.status == "ok"
            and self.final_max_abs_error_mm <= HELD_BAND_MM
        )


def rollout(
    env: gymnasium.Env, policy: Policy, seed: int | None = None, options: Mapping[str, Any] | None = None
) -> Episode:
    """Run ``policy`` for one episode of ``env`` from ``reset(seed=seed, options=options)``."""
    from maglev.gym.env import levitation_env  # the twin, imported when an episode is run

    raw = levitation_env(env)
    observation, info = env.reset(seed=seed, options=dict(options) if options else None)
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset(observation)
    total, steps, error_sum = 0.0, 0, 0.0
    final: collections.deque[float] = collections.deque(maxlen=max(1, round(FINAL_WINDOW_S * raw.options.rate_hz)))
    terminated = truncated = False
    while not (terminated or truncated):
        observation, reward, terminated, truncated, info = env.step(policy(observation))
        total += float(reward)
        steps += 1
        error = abs(float(raw.reference_m) - info["gap_m"])
        error_sum += error
        final.append(error)
    return Episode(
        seed=seed,
        episode_return=total,
        steps=steps,
        terminated=bool(terminated),
        truncated=bool(truncated),
        status=info["status"],
        mean_abs_error_mm=error_sum / steps * 1e3 if steps else 0.0,
        episode_steps=raw.options.episode_steps,
        final_max_abs_error_mm=max(final) * 1e3 if final else math.nan,
    )


def compare(
    env: gymnasium.Env, policies: Mapping[str, Policy], seeds: Sequence[int], options: Mapping[str, Any] | None = None
) -> dict[str, list[Episode]]:
    """Every policy on the episodes of ``seeds``: name → its episodes, in the seeds' order."""
    return {name: [rollout(env, policy, seed, options) for seed in seeds] for name, policy in policies.items()}
