"""The MAGLEV twin as Gymnasium environments (``pip install 'maglev-twin[gym]'``).

    import gymnasium as gym
    import maglev.gym                      # registers the ids below
    env = gym.make("maglev/Levitation-v0")

or, without the import, ``gym.make("maglev.gym:maglev/Levitation-v0")`` (Gymnasium imports
the module named before the colon).  Gymnasium 1.0 removed the plugin entry points through
which older versions registered packages' environments on ``import gymnasium``.

| id | task |
|---|---|
| ``maglev/Levitation-v0`` | hold a set-point drawn in 7–11 mm, from levitating near it; 2 s |
| ``maglev/LevitationServo-v0`` | eq. (37)'s multi-sine about 9 mm, from the post (the ``servo`` scenario); 10 s |

Any field of ``EnvOptions`` is a keyword of ``gym.make`` (``action="voltage"``,
``rate_hz=500``, ``randomization={"mass_fraction": 0.1}``, …).  See ``docs/gym.md``.

- :class:`LevitationEnv`, :class:`EnvOptions`, :class:`DomainRandomization`, :class:`Reward`;
- :class:`Normalized`: observations and actions on [−1, 1];
- :class:`ControllerPolicy`: any project controller (EIMC, PIV, LQR, …) as a policy;
- :func:`rollout`, :func:`compare`: policies on the same seeded episodes.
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

_EXPORTS = {
    "LevitationEnv": "maglev.gym.env:LevitationEnv",
    "EnvOptions": "maglev.gym.options:EnvOptions",
    "DomainRandomization": "maglev.gym.options:DomainRandomization",
    "Reward": "maglev.gym.reward:Reward",
    "Normalized": "maglev.gym.wrappers:Normalized",
    "ControllerPolicy": "maglev.gym.policy:ControllerPolicy",
    "rollout": "maglev.gym.evaluate:rollout",
    "compare": "maglev.gym.evaluate:compare",
    "Episode": "maglev.gym.evaluate:Episode",
}

__all__ = sorted(_EXPORTS) + ["ENVIRONMENTS", "register_envs"]


def register_envs() -> None:
    """Register every id of ``ENVIRONMENTS`` with Gymnasium (again is harmless)."""
    for env_id, kwargs in ENVIRONMENTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point=ENTRY_POINT,
                vector_entry_point="maglev.gym.vector:LevitationVectorEnv",
                kwargs=dict(kwargs),
            )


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
