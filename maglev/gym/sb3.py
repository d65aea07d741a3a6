"""Stable-Baselines3's door to the native vector environment: ``sb3_vec_env(num_envs=N, **options)``.

SB3 trains on its own ``VecEnv`` protocol, whose autoreset is the same step's: a member whose
episode ends at step k returns, at that step, the reset's observation, its last one in
``info["terminal_observation"]``, ``done = terminated or truncated`` and
``info["TimeLimit.truncated"] = truncated and not terminated`` (what ``DummyVecEnv`` does with
single environments).  The batched ``LevitationVectorEnv`` (``maglev.gym.vector``) resets on the
next step instead (Gymnasium's ``NEXT_STEP``), so each step here is

    obs, r, terminated, truncated = vector.step(a)              all N members, one batched step
    done = terminated | truncated
    obs[done] = vector.reset(options={"reset_mask": done})      those members only, at once

and member i's observations, rewards, dones and infos are those of ``DummyVecEnv`` over N
``LevitationEnv`` seeded alike (``tests/test_gym.py`` compares them).  Rewards are float32, as
``DummyVecEnv`` gives them; observations are the environment's (float32 by default).

    from stable_baselines3 import PPO
    from maglev.gym import sb3_vec_env
    model = PPO("MlpPolicy", sb3_vec_env(num_envs=16, rate_hz=250), seed=0).learn(100_000)

``get_attr``, ``set_attr`` and ``env_method`` reach the members' ``LevitationEnv``
(``vector.envs``): reading is safe; a member's state is the batch's to change, so setting
attributes changes nothing the batch steps.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from maglev.gym.vector import LevitationVectorEnv


class LevitationSB3VecEnv(VecEnv):
    """SB3's ``VecEnv`` over a ``LevitationVectorEnv`` (module docstring)."""

    def __init__(self, vector: LevitationVectorEnv):
        self.vector = vector
        super().__init__(vector.num_envs, vector.single_observation_space, vector.single_action_space)
        self.metadata = {**vector.metadata, "render_modes": []}
        self._actions: np.ndarray | None = None

    # ---- SB3's protocol ------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Every member, with the seeds of ``seed()`` and the options of ``set_options()`` (once)."""
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        options = self._options[0]
        if any(o != options for o in self._options):
            raise ValueError("LevitationSB3VecEnv.reset: set_options with one table for every member")
        obs, infos = self.vector.reset(seed=seeds, options=dict(options) or None)
        self.reset_infos = _per_member(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("LevitationSB3VecEnv.step_wait() without step_async()")
        obs, reward, terminated, truncated, infos = self.vector.step(self._actions)
        self._actions = None
        done = terminated | truncated
        members = _per_member(infos, self.num_envs)
        for i, info in enumerate(members):
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        if done.any():
            rows = np.flatnonzero(done).tolist()
            for i in rows:
                members[i]["terminal_observation"] = obs[i].copy()
            fresh, reset_infos = self.vector.reset(options={"reset_mask": done})
            obs[rows] = fresh[rows]
            started = _per_member(reset_infos, self.num_envs)
            for i in rows:
                self.reset_infos[i] = started[i]
        return obs, reward.astype(np.float32), done, members

    def close(self) -> None:
        self.vector.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [env.get_wrapper_attr(attr_name) for env in self._members(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for env in self._members(indices):
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return [env.get_wrapper_attr(method_name)(*method_args, **method_kwargs) for env in self._members(indices)]

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        from stable_baselines3.common.env_util import is_wrapped

        return [is_wrapped(env, wrapper_class) for env in self._members(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs  # the batched environment does not render

    def _members(self, indices: VecEnvIndices) -> list[gymnasium.Env]:
        return [self.vector.envs[i] for i in self._get_indices(indices)]


def _per_member(infos: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's vector infos (arrays, each with a ``_key`` mask) as SB3's list of dicts, the
    numbers as Python's (what a single environment's info holds)."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get("_" + key)
        rows = range(n) if mask is None else np.flatnonzero(mask).tolist()
        if isinstance(value, dict):
            items: Sequence[Any] = _per_member(value, n)
        elif isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype != object:
            items = value.tolist()  # one conversion for the whole column
        else:
            items = value
        for i in rows:
            out[i][key] = items[i]
    return out


def sb3_vec_env(
    num_envs: int = 8,
    env_id: str = "maglev/Levitation-v0",
    *,
    seed: int | None = None,
    batched: bool | None = None,
    monitor: bool = True,
    **options: Any,
) -> VecEnv:
    """N members of ``env_id`` with ``options`` (``EnvOptions`` fields) as one SB3 ``VecEnv``,
    stepped as one batch (``LevitationVectorEnv``; ``batched`` as it takes it).  ``seed``: member
    i's first episode is seeded s + i (SB3's ``VecEnv.seed``).  ``monitor``: wrapped in SB3's
    ``VecMonitor``, which records the episodes' returns and lengths for SB3's logs."""
    spec = gymnasium.spec(env_id)
    vector = LevitationVectorEnv(num_envs=num_envs, batched=batched, **(dict(spec.kwargs) | options))
    env: VecEnv = LevitationSB3VecEnv(vector)
    if seed is not None:
        env.seed(seed)
    return VecMonitor(env) if monitor else env
