"""``Normalized``: today's (``legacy``) observation and physical action on [−1, 1], by fixed
affine maps.  The default options already give a scaled observation and a normalised action
(``maglev.gym.observation``, ``EnvOptions.action_units``): this wrapper is for
``observation="legacy", action_units="physical"`` (``maglev.gym.LEGACY``).

Each physical quantity q with its natural range [q_lo, q_hi] is mapped as

    q̃ = (q − c)/h,   c = (q_lo + q_hi)/2,   h = (q_hi − q_lo)/2

    gap y and reference r   [0, T_b] = [0, 14 mm]         (the ball's travel)
    current I_m             [0, 3] A                       (Quanser's command limit)
    action and u_{k−1}      the action's range: [0, 3] A, or [−24, 24] V

so that a policy's action ã ∈ [−1, 1] is the command u = c_u + h_u·ã.  The maps are constants
of the plant, not running statistics (Gymnasium's ``NormalizeObservation``): a policy reads
the same numbers in every run and on every machine, and the reward is the raw environment's.
A reading beyond its natural range (noise on the post, a negative current in voltage mode)
maps beyond ±1; the observation space holds the mapped bounds of the raw space.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A


class Normalized(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """Observation q̃ = (q − c)/h per component and action u = c_u + h_u·ã (module docstring)."""

    def __init__(self, env: gymnasium.Env):
        gymnasium.utils.RecordConstructorArgs.__init__(self)
        gymnasium.Wrapper.__init__(self, env)
        from maglev.gym.env import levitation_env  # the twin, imported when a wrapper is made

        raw = levitation_env(env)
        if raw.options.observation.kind != "legacy" or raw.options.action_units != "physical":
            raise TypeError(
                "Normalized: wraps observation='legacy', action_units='physical' (maglev.gym.LEGACY); found "
                f"observation kind {raw.options.observation.kind!r}, action_units {raw.options.action_units!r}, "
                "which are scaled already"
            )
        travel = raw.nominal_params.travel_m
        low, high = raw.action_space.low[0], raw.action_space.high[0]
        current_low, current_high = CURRENT_COMMAND_LIMITS_A
        lows = np.array([0.0, current_low, 0.0, low])
        highs = np.array([travel, current_high, travel, high])
        self.centre = (lows + highs) / 2
        self.half_range = (highs - lows) / 2
        self._action_centre, self._action_half = (low + high) / 2, (high - low) / 2
        space = env.observation_space
        if not isinstance(space, spaces.Box):
            raise TypeError(f"Normalized: the observation space is a {type(space).__name__}, not a Box")
        self.observation_space = spaces.Box(
            self.to_normalized(space.low), self.to_normalized(space.high), dtype=np.float64
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float64)

    def to_normalized(self, observation: np.ndarray) -> np.ndarray:
        """q̃ = (q − c)/h."""
        return (np.asarray(observation, dtype=np.float64) - self.centre) / self.half_range

    def to_physical(self, observation: np.ndarray) -> np.ndarray:
        """q = c + h·q̃ (for a controller that reads SI units)."""
        return self.centre + self.half_range * np.asarray(observation, dtype=np.float64)

    def action_to_physical(self, action) -> np.ndarray:
        """u = c_u + h_u·ã."""
        return self._action_centre + self._action_half * np.asarray(action, dtype=np.float64)

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        return self.to_normalized(observation), info

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(self.action_to_physical(action))
        return self.to_normalized(observation), reward, terminated, truncated, info
