"""The MAGLEV twin as Gymnasium environments (``pip install 'maglev-twin[gym]'``).

    import gymnasium as gym
    import maglev.gym                      # registers the ids below
    env = gym.make("maglev/Levitation-v0")

or, without the import, ``gym.make("maglev.gym:maglev/Levitation-v0")`` (Gymnasium imports
the module named before the colon).  Gymnasium 1.0 removed the plugin entry points through
which older versions registered packages' environments on ``import gymnasium``.

| id | task | ``max_episode_steps`` |
|---|---|---|
| ``maglev/Levitation-v0`` | hold a set-point drawn in 7–11 mm, from levitating near it; 2 s | 2 000 |
| ``maglev/LevitationServo-v0`` | eq. (37)'s multi-sine about 9 mm, from the post (``servo``); 10 s | 10 000 |

Any field of ``EnvOptions`` is a keyword of ``gym.make`` (``action="voltage"``,
``rate_hz=500``, ``randomization={"mass_fraction": 0.1}``, …).  Each id registers its default
episode's steps as ``max_episode_steps`` (Gymnasium's ``TimeLimit``); :func:`make` is
``gym.make`` with the ``TimeLimit`` set from the options, for a changed ``episode_s`` or
``rate_hz``.  Today's observation, reward and action: ``observation="legacy",
reward="legacy", action_units="physical"``.  See ``docs/gym.md``.

- :class:`LevitationEnv`, :class:`EnvOptions`, :class:`DomainRandomization`, :class:`Reward`;
- :class:`Normalized`: observations and actions on [−1, 1];
- :class:`ControllerPolicy`: any project controller (EIMC, PIV, LQR, …) as a policy;
- :func:`rollout`, :func:`compare`: policies on the same seeded episodes, as :class:`Episode` records;
- :func:`benchmark`: a policy's score on fixed episodes (random actions 0, LQR 1) and robustness variants;
- :func:`sb3_vec_env`: Stable-Baselines3's ``VecEnv`` over the batched vector environment (the ``rl`` extra);
- ``python -m maglev.gym.train --algo ppo|sac|td3 --minutes M --out DIR``: the recipe.

Each id carries a ``reward_threshold``: the return of an episode held 0.1 mm off its reference.
"""

from __future__ import annotations

import importlib

try:
    import gymnasium
except ImportError as error:  # the extra is not installed
    raise ImportError(f"maglev.gym needs Gymnasium ({error}): pip install 'maglev-twin[gym]'") from None

ENTRY_POINT = "maglev.gym.env:LevitationEnv"

#: id → the ``EnvOptions`` fields it sets (the rest keep their defaults)
ENVIRONMENTS = {
    "maglev/Levitation-v0": {},
    "maglev/LevitationServo-v0": {"task": "servo", "initial": "post", "setpoint_mm": 9.0, "episode_s": 10.0},
}

#: Today's observation, reward and action space (the ids' behaviour before issue 27).
LEGACY = {"observation": "legacy", "reward": "legacy", "action_units": "physical"}

_EXPORTS = {
    "LevitationEnv": "maglev.gym.env:LevitationEnv",
    "EnvOptions": "maglev.gym.options:EnvOptions",
    "Observation": "maglev.gym.observation:Observation",
    "DomainRandomization": "maglev.gym.options:DomainRandomization",
    "Reward": "maglev.gym.reward:Reward",
    "Normalized": "maglev.gym.wrappers:Normalized",
    "ControllerPolicy": "maglev.gym.policy:ControllerPolicy",
    "rollout": "maglev.gym.evaluate:rollout",
    "compare": "maglev.gym.evaluate:compare",
    "Episode": "maglev.gym.evaluate:Episode",
    "sb3_vec_env": "maglev.gym.sb3:sb3_vec_env",
    "benchmark": "maglev.gym.benchmark:benchmark",
    "BenchmarkResult": "maglev.gym.benchmark:BenchmarkResult",
}

__all__ = sorted(_EXPORTS) + ["ENVIRONMENTS", "LEGACY", "make", "register_envs", "reward_threshold"]


#: the tracking error of the reward threshold's reference hold [mm]
SOLVED_ERROR_MM = 0.1


def _episode_steps(fields: dict) -> int:
    from maglev.gym.options import EnvOptions

    return EnvOptions(**fields).episode_steps


def reward_threshold(fields: dict) -> float:
    """An id's ``reward_threshold``: the return of a whole episode held ``SOLVED_ERROR_MM`` off
    its reference at its farthest gap (the largest set-point, plus eq. (37)'s 1.5 mm on the servo
    task, the costliest current): N·(1 − w_e·φ(0.1 mm) − w_u·(I_0(x_max)/u_max)²), with the
    id's default shaped reward (about 0.92 a step)."""
    from maglev.gym.options import SERVO_AMPLITUDE_MM, EnvOptions
    from maglev.sim.fields import nominal_params

    options = EnvOptions(**fields)
    farthest_m = (options.setpoint_mm[1] + (SERVO_AMPLITUDE_MM if options.task == "servo" else 0.0)) * 1e-3
    current = nominal_params().equilibrium_current_A(farthest_m)
    return options.episode_steps * options.reward(SOLVED_ERROR_MM * 1e-3, current / options.action_scale)


def register_envs() -> None:
    """Register every id of ``ENVIRONMENTS`` with Gymnasium, ``max_episode_steps`` its default
    episode's steps (again is harmless)."""
    for env_id, kwargs in ENVIRONMENTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point=ENTRY_POINT,
                vector_entry_point="maglev.gym.vector:LevitationVectorEnv",
                kwargs=dict(kwargs),
                max_episode_steps=_episode_steps(dict(kwargs)),
                reward_threshold=reward_threshold(dict(kwargs)),
            )


def make(env_id: str, **fields) -> gymnasium.Env:
    """``gymnasium.make(env_id, **fields)`` with the ``TimeLimit`` at the options' episode:
    round(episode_s·rate_hz) steps, whatever ``episode_s`` and ``rate_hz`` are given."""
    spec = gymnasium.spec(env_id)
    make_only = ("render_mode", "max_episode_steps", "disable_env_checker")  # gym.make's, not EnvOptions'
    options = dict(spec.kwargs) | {k: v for k, v in fields.items() if k not in make_only}
    fields.setdefault("max_episode_steps", _episode_steps(options))
    return gymnasium.make(env_id, **fields)


register_envs()


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'maglev.gym' has no attribute {name!r}")
    module, _, attr = _EXPORTS[name].partition(":")
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
