"""``maglev.gym.benchmark(policy, variant)``: a policy scored on fixed episodes against two baselines.

The episodes (``EPISODE_SEEDS``, ten): ``maglev/Levitation-v0`` reset with seeds 10 000 … 10 009,
each seed fixing the set-point (uniform in 7–11 mm), the levitating start (within ±0.5 mm of it,
at rest), the sensor's noise and, under a randomisation, the plant; 2 s each at the variant's
rate, the id's default shaped reward.  ``benchmark_episodes()`` lists their set-points and
plants; ``docs/gym.md`` prints them.  The variants (``VARIANTS``) change one thing each:

    nominal     the id's defaults: 1 kHz, the nominal plant, no delay
    declared    randomization="declared" (±5 % M_b and K_m, ±10 % R_c and L_c, the sensor's
                gain ±2 % and offset ±0.1 mm, σ in 0–0.01 mm, 0–2 ms of added delay)
    delay-2ms   command_delay_ms=2 (two samples; known to the controllers' designs)
    500Hz       rate_hz=500 (Quanser's 2 ms period)

On each variant's episodes, with R/N an episode's return per step of the whole episode
(``Episode.return_per_step``) and the means over the ten episodes:

    score = (mean R/N(policy) − mean R/N(random)) / (mean R/N(LQR) − mean R/N(random))

so that uniform random actions (``action_space.sample()``, seeded by the episode's seed) score 0
and the built-in LQR (``ControllerPolicy(env, "lqr")``, designed at the variant's rate and
delay, on the nominal plant) scores 1, both run on the same episodes each time (never a stored
number).  An episode is *held* (``Episode.held``) when it runs its whole length with the ball
up and ends within ``HELD_BAND_MM`` (0.5 mm) of the set-point over its last second.

A policy is a controller's name (``"lqr"``, ``"piv"``, ``"eimc"``, anything a run can name:
designed for each variant's environment), ``"random"``, a Stable-Baselines3 model (its
deterministic ``predict``), a ``maglev.gym.train.TrainedPolicy``, or any callable from the
observation to the action (with an optional ``reset(observation)``).  The observation is one
layout at every rate, delay and randomisation (``maglev.gym.observation``), so a learned policy
is scored on every variant; a policy whose observation or action space is not the
environment's is refused in one line naming both.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium
import numpy as np
from pydantic import BaseModel

from maglev.gym.evaluate import HELD_BAND_MM, Episode, Policy, rollout
from maglev.sim.errors import ConfigError

BENCHMARK_ID = "maglev/Levitation-v0"
#: the episodes' seeds (each fixes the set-point, the start, the noise and any drawn plant)
EPISODE_SEEDS = tuple(range(10_000, 10_010))
#: the validation episodes' seeds: drawn as the benchmark's are, never scored; a recipe selects
#: its checkpoint on these (selecting on the scored episodes would fit the score itself)
VALIDATION_SEEDS = tuple(range(20_000, 20_010))
#: variant → the ``EnvOptions`` fields it sets over the id's defaults
VARIANTS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "declared": {"randomization": "declared"},
    "delay-2ms": {"command_delay_ms": 2.0},
    "500Hz": {"rate_hz": 500.0},
}
#: the fields a policy's interface may set (its observation and action); the episodes are fixed
INTERFACE_FIELDS = ("observation", "action", "action_units")


@dataclass(frozen=True)
class BenchmarkResult:
    """A policy on one variant's episodes (module docstring).

    Attributes
    ----------
    policy : its label; variant : the variant's name; fields : the environment's options.
    score : (R/N − R/N_random)/(R/N_LQR − R/N_random), the means over the episodes.
    return_per_step : mean R/N; held : episodes held (of ``len(episodes)``).
    mean_abs_error_mm : mean |r − x_b| over the episodes' steps [mm].
    baselines : {"random": mean R/N, "lqr": mean R/N} on the same episodes.
    episodes : the ``Episode`` records.
    """

    policy: str
    variant: str
    fields: dict[str, Any]
    score: float
    return_per_step: float
    held: int
    mean_abs_error_mm: float
    baselines: dict[str, float]
    episodes: list[Episode] = field(repr=False)

    def as_dict(self) -> dict[str, Any]:
        """The result as JSON-ready data (the episodes' seeds, R/N, held and errors included)."""
        return {
            "policy": self.policy,
            "variant": self.variant,
            "fields": json.loads(json.dumps(self.fields, default=str)),
            "score": self.score,
            "return_per_step": self.return_per_step,
            "held": self.held,
            "episodes": len(self.episodes),
            "mean_abs_error_mm": self.mean_abs_error_mm,
            "baselines": dict(self.baselines),
            "held_band_mm": HELD_BAND_MM,
            "per_episode": [
                {
                    "seed": e.seed,
                    "return_per_step": e.return_per_step,
                    "held": e.held,
                    "status": e.status,
                    "steps": e.steps,
                    "mean_abs_error_mm": e.mean_abs_error_mm,
                    "final_max_abs_error_mm": e.final_max_abs_error_mm,
                }
                for e in self.episodes
            ],
        }


def _as_json(value: Any) -> Any:
    """An interface's settings object (an ``Observation``, a ``Reward``) as the table of its
    fields, which ``make_env`` takes back; anything else as its text."""
    return value.model_dump() if isinstance(value, BaseModel) else str(value)


def variant_fields(variant: str, **interface: Any) -> dict[str, Any]:
    """The options of ``variant``'s environment, with the policy's ``interface`` fields."""
    if variant not in VARIANTS:
        raise ConfigError(f"benchmark: variant = {variant!r}: must be one of {', '.join(VARIANTS)}")
    unknown = sorted(set(interface) - set(INTERFACE_FIELDS))
    if unknown:
        raise ConfigError(
            f"benchmark: {', '.join(unknown)} would change the episodes; a policy may set only "
            f"{', '.join(INTERFACE_FIELDS)}"
        )
    return dict(VARIANTS[variant]) | interface


def make_env(variant: str = "nominal", **interface: Any) -> gymnasium.Env:
    """The environment of ``variant``'s episodes (``maglev.gym.make`` of ``BENCHMARK_ID``)."""
    import maglev.gym

    return maglev.gym.make(BENCHMARK_ID, **variant_fields(variant, **interface))


def benchmark(
    policy: Any,
    variant: str = "nominal",
    *,
    episodes: int | None = None,
    label: str | None = None,
    validation: bool = False,
    **interface: Any,
) -> BenchmarkResult:
    """``policy`` on ``variant``'s episodes, scored against random actions and LQR (module
    docstring).  ``episodes``: the first n of ``EPISODE_SEEDS`` (all ten by default), or with
    ``validation`` of ``VALIDATION_SEEDS`` (for choosing among checkpoints); ``interface``: the
    policy's ``observation``, ``action`` or ``action_units`` (a ``TrainedPolicy`` brings its own)."""
    interface = dict(getattr(policy, "interface", {})) | interface
    fields = variant_fields(variant, **interface)
    seeds = _seeds(episodes, VALIDATION_SEEDS if validation else EPISODE_SEEDS)
    env = make_env(variant, **interface)
    make_policy, name = _policy(policy, env)
    runs = [rollout(env, make_policy(seed), seed=seed) for seed in seeds]
    baselines = _baselines(variant, json.dumps(interface, sort_keys=True, default=_as_json), seeds)
    mean = float(np.mean([e.return_per_step for e in runs]))
    return BenchmarkResult(
        policy=label or name,
        variant=variant,
        fields=fields,
        score=(mean - baselines["random"]) / (baselines["lqr"] - baselines["random"]),
        return_per_step=mean,
        held=sum(e.held for e in runs),
        mean_abs_error_mm=float(np.mean([e.mean_abs_error_mm for e in runs])),
        baselines=baselines,
        episodes=runs,
    )


def benchmark_all(policy: Any, *, episodes: int | None = None, label: str | None = None, **interface: Any):
    """``benchmark`` on every variant: variant → ``BenchmarkResult``."""
    return {v: benchmark(policy, v, episodes=episodes, label=label, **interface) for v in VARIANTS}


def benchmark_episodes(variant: str = "nominal") -> list[dict[str, Any]]:
    """The episodes of ``variant``: each seed's set-point [mm], start [mm] and plant (from its reset)."""
    env = make_env(variant)
    rows = []
    for seed in EPISODE_SEEDS:
        _, info = env.reset(seed=seed)
        rows.append(
            {
                "seed": seed,
                "setpoint_mm": info["setpoint_m"] * 1e3,
                "initial_gap_mm": info["initial_gap_m"] * 1e3,
                "command_delay_samples": info["command_delay_samples"],
                "noise_std_mm": info["noise_std_m"] * 1e3,
                "plant": info["plant"],
                "sensor": info["sensor"],
            }
        )
    return rows


def _seeds(episodes: int | None, seeds: tuple[int, ...]) -> tuple[int, ...]:
    if episodes is None:
        return seeds
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= len(seeds):
        raise ConfigError(f"benchmark: episodes = {episodes!r}: must be a whole number in [1, {len(seeds)}]")
    return seeds[:episodes]


@functools.lru_cache(maxsize=64)
def _baselines(variant: str, interface_json: str, seeds: tuple[int, ...]) -> dict[str, float]:
    """Random actions' and LQR's mean R/N on the same episodes (computed once per process)."""
    env = make_env(variant, **json.loads(interface_json))
    out = {}
    for name in ("random", "lqr"):
        make_policy, _ = _policy(name, env)
        out[name] = float(np.mean([rollout(env, make_policy(seed), seed=seed).return_per_step for seed in seeds]))
    return out


def _policy(policy: Any, env: gymnasium.Env) -> tuple[Callable[[int], Policy], str]:
    """(seed → the policy for that episode, its label)."""
    from maglev.gym.policy import ControllerPolicy

    if isinstance(policy, str) and policy == "random":
        space = env.action_space

        def random(seed: int) -> Policy:
            space.seed(seed)
            return lambda observation: space.sample()

        return random, "random"
    if isinstance(policy, str) or _is_controller(policy):
        controller = ControllerPolicy(env, policy)
        return (lambda seed: controller), controller.label
    _check_spaces(policy, env)
    if hasattr(policy, "predict"):

        def act(observation: np.ndarray) -> np.ndarray:
            return policy.predict(observation, deterministic=True)[0]

        return (lambda seed: act), getattr(policy, "label", type(policy).__name__)
    if callable(policy):
        return (lambda seed: policy), getattr(policy, "label", getattr(policy, "__name__", type(policy).__name__))
    raise ConfigError(
        f"benchmark: policy {policy!r} is none of a controller's name, 'random', an SB3 model or a callable"
    )


def _is_controller(policy: Any) -> bool:
    """A controller class or object (what ``ControllerPolicy`` takes besides a name)."""
    return isinstance(policy, type) or (hasattr(policy, "step") and hasattr(policy, "reset") and not callable(policy))


def _check_spaces(policy: Any, env: gymnasium.Env) -> None:
    """A policy that declares its spaces (an SB3 model does) must take this environment's."""
    for which in ("observation_space", "action_space"):
        own = getattr(policy, which, None)
        theirs = getattr(env, which)
        if isinstance(own, gymnasium.spaces.Box) and own.shape != theirs.shape:
            rate = getattr(policy, "rate_hz", None)
            trained = f" (trained at {rate:g} Hz)" if rate else ""
            raise ConfigError(
                f"benchmark: the policy{trained} has a {which} of shape {own.shape}; this variant's environment "
                f"has {theirs.shape}: give the policy's observation options (observation=…)"
            )
