"""The recipe: ``python -m maglev.gym.train --algo ppo|sac|td3 --minutes M --out DIR``.

Stable-Baselines3 (``pip install 'maglev-twin[rl]'``) trains ``MlpPolicy`` on ``sb3_vec_env``:
N members of ``maglev/Levitation-v0`` stepped as one batch, at the benchmark's 1 kHz with its
default observation (one layout at every rate and delay), shaped reward and actions on [−1, 1],
from wider starts than the benchmark's (``TRAIN_FIELDS``: within ±1 mm of the set-point, moving
at up to ±20 mm/s), torch on one thread.  The discount is time-scaled: γ = 0.99 per 4 ms,
γ = 0.99^(T/4 ms) = 0.9975 at 1 kHz (a horizon 1/(1 − γ) of 0.4 s whatever the rate).  Each
algorithm's settings are ``ALGORITHMS`` below (SB3's defaults but where named); the learning
rate decays linearly with the wall time to 5 % at the end of the budget.

``--minutes`` is the wall time of the training and its scorings; ``decisions_per_s`` counts
the training's seconds only.  Every ``--eval-every`` decisions the deterministic policy is
scored on ``--eval-episodes`` validation episodes (``maglev.gym.benchmark.VALIDATION_SEEDS``:
drawn as the benchmark's, never scored), and so is the last policy; the best of these
checkpoints is kept (a policy can get worse as it trains on: docs/gym.md) and scored at the
end on the benchmark's ten episodes (nominal):
score = (R/N − R/N_random)/(R/N_LQR − R/N_random), 0 for uniform random actions, 1 for LQR.

Writes into ``--out`` (all or nothing: ``maglev.outputs.OutputDir``): ``result.json`` (the
score, held, return per step and tracking error, the decisions trained and the decisions per
second of training, the wall time, the machine's load, the settings), ``curve.csv`` and
``learning_curve.png`` (score against decisions and minutes), ``model.zip`` (SB3's; load it
with :func:`load`).  A bad option is one line on stderr, exit 2.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from maglev.gym.options import EnvOptions
from maglev.sim.errors import ConfigError

ENV_ID = "maglev/Levitation-v0"
#: the training environment's options over the id's defaults (the benchmark's episodes start
#: within ±0.5 mm, at rest: training covers more)
TRAIN_FIELDS: dict[str, Any] = {"initial_offset_mm": 1.0, "initial_velocity_mm_s": 20.0}
#: γ per 4 ms, scaled to the rate: γ = GAMMA_PER_4MS^(T/4 ms)
GAMMA_PER_4MS = 0.99
ALGOS = ("ppo", "sac", "td3")


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """An algorithm's settings: the members stepped at once and SB3's keyword arguments."""

    envs: int
    kwargs: dict[str, Any]


#: SAC's and TD3's settings (the same: both learn from a replay buffer of 8 members' decisions)
OFF_POLICY: dict[str, Any] = {
    "buffer_size": 300_000,
    "batch_size": 256,
    "learning_starts": 5_000,
    "train_freq": 1,
    "gradient_steps": 8,
    "learning_rate": 3e-4,
    "policy_kwargs": {"net_arch": [64, 64]},
}

ALGORITHMS = {
    # on-policy: many members amortise the policy's forward pass; 2 048 decisions a rollout
    "ppo": Algorithm(
        16,
        {
            "n_steps": 128,
            "batch_size": 256,
            "n_epochs": 10,
            "gae_lambda": 0.95,
            "learning_rate": 3e-4,
            "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -2.0},
        },
    ),
    # off-policy: a gradient step per decision (8 members, 8 steps per batch of them): on the
    # shared machine 2 steps per batch had scored 0.05 after 42 688 decisions, 8 scored 0.58
    # after 10 000, at 126 decisions a second against 121 (docs/gym.md)
    "sac": Algorithm(8, OFF_POLICY),
    "td3": Algorithm(8, OFF_POLICY),
}
#: TD3's exploration: Gaussian action noise of this σ (of the half-range)
TD3_NOISE = 0.1


def gamma(rate_hz: float) -> float:
    """γ = 0.99^(T/4 ms): the same horizon in seconds at every rate."""
    return GAMMA_PER_4MS ** (1.0 / (4e-3 * rate_hz))


@dataclasses.dataclass
class TrainedPolicy:
    """A recipe's model with what it was trained on: ``benchmark`` takes it as it is.

    Attributes
    ----------
    model : the SB3 model; rate_hz : its training rate [Hz]; interface : the observation and
    action options it was trained with; label : e.g. ``PPO``.
    """

    model: Any
    rate_hz: float
    interface: dict[str, Any]
    label: str

    @property
    def observation_space(self):
        return self.model.observation_space

    @property
    def action_space(self):
        return self.model.action_space

    def predict(self, observation, deterministic: bool = True):
        return self.model.predict(observation, deterministic=deterministic)

    def __call__(self, observation):
        return self.model.predict(observation, deterministic=True)[0]


def load(directory: Path | str) -> TrainedPolicy:
    """The policy a recipe wrote into ``directory`` (its ``model.zip`` and ``result.json``)."""
    directory = Path(directory)
    try:
        result = json.loads((directory / "result.json").read_text())
        algo, fields = result["algo"], result["env_fields"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ConfigError(f"{str(directory)!r}: no recipe's result.json there ({error!r})") from None
    if algo not in ALGOS:
        raise ConfigError(f"{str(directory)!r}: result.json names algo {algo!r}; the recipe's are {', '.join(ALGOS)}")
    model = _sb3_class(algo).load(directory / "model.zip", device="cpu")
    interface = {k: fields[k] for k in ("observation", "action", "action_units") if k in fields}
    return TrainedPolicy(model, float(fields.get("rate_hz", 1000.0)), interface, algo.upper())


def _sb3_class(algo: str):
    import stable_baselines3

    return getattr(stable_baselines3, algo.upper())


def train(
    algo: str,
    minutes: float,
    out: Path,
    *,
    seed: int = 0,
    max_decisions: int | None = None,
    eval_every: int = 100_000,
    eval_episodes: int = 5,
    final_episodes: int | None = None,
    envs: int | None = None,
    progress=None,
) -> dict[str, Any]:
    """Train ``algo`` for ``minutes`` of wall time (or ``max_decisions``), write ``out`` (staged,
    all or nothing) and return ``result.json``'s content."""
    from maglev.outputs import OutputDir, save_figure_atomic, write_csv_atomic, write_json_atomic

    _check(algo, minutes, max_decisions, eval_every, eval_episodes, final_episodes, envs)
    try:
        import stable_baselines3  # noqa: F401
        import torch
    except ImportError as missing:
        raise ConfigError(
            f"--algo {algo}: the recipe needs Stable-Baselines3 and torch ({missing.name} is not installed): "
            "pip install 'maglev-twin[rl]'"
        ) from None

    from maglev.gym.benchmark import benchmark
    from maglev.gym.sb3 import sb3_vec_env

    output = OutputDir.claim("train", out)  # a bad --out is refused before any work
    torch.set_num_threads(1)
    settings = ALGORITHMS[algo]
    n = envs or settings.envs
    fields = dict(TRAIN_FIELDS)
    rate = EnvOptions(**fields).rate_hz
    venv = sb3_vec_env(n, ENV_ID, seed=seed, **fields)
    kwargs = copy.deepcopy(settings.kwargs)  # SB3 writes into policy_kwargs (SAC its use_sde): never ours
    lr = kwargs.pop("learning_rate")
    budget_s = minutes * 60.0
    start = time.perf_counter()

    def learning_rate(_progress: float) -> float:
        return lr * max(0.05, 1.0 - (time.perf_counter() - start) / budget_s)

    if algo == "td3":
        import numpy as np
        from stable_baselines3.common.noise import NormalActionNoise

        kwargs["action_noise"] = NormalActionNoise(np.zeros(1), TD3_NOISE * np.ones(1))
    model = _sb3_class(algo)(
        "MlpPolicy", venv, learning_rate=learning_rate, gamma=gamma(rate), seed=seed, verbose=0, device="cpu", **kwargs
    )
    label = algo.upper()
    curve: list[dict[str, float]] = []
    scoring_s = 0.0  # the wall time spent scoring, not training

    def evaluate(episodes: int | None, validation: bool):
        nonlocal scoring_s
        began = time.perf_counter()
        result = benchmark(model, "nominal", episodes=episodes, label=label, validation=validation)
        scoring_s += time.perf_counter() - began
        return result

    best: dict[str, Any] = {"score": -math.inf}  # the best checkpoint on the validation episodes

    def record(decisions: int, result, validation: bool = True) -> None:
        wall = time.perf_counter() - start
        curve.append(
            {
                "decisions": float(decisions),
                "wall_min": wall / 60.0,
                "validation": float(validation),
                "score": result.score,
                "return_per_step": result.return_per_step,
                "held": float(result.held),
            }
        )
        if validation and result.score > best["score"]:
            best.update(score=result.score, decisions=decisions, state=copy.deepcopy(model.policy.state_dict()))
        if progress:
            rate = model.num_timesteps / max(wall - scoring_s, 1e-9)  # the training's decisions a second so far
            which = "validation" if validation else "benchmark"
            progress(
                f"{label}: {decisions} decisions, {wall / 60:.1f} min ({rate:.0f} decisions/s): {which} score "
                f"{result.score:.3f} (R/N {result.return_per_step:.3f}, held {result.held}/{len(result.episodes)})"
            )

    from stable_baselines3.common.callbacks import BaseCallback

    class Budget(BaseCallback):
        """Stops at the wall-time budget; scores the policy every ``eval_every`` decisions."""

        def __init__(self):
            super().__init__()
            self.next_eval = eval_every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_eval:
                self.next_eval += eval_every
                record(self.num_timesteps, evaluate(eval_episodes, validation=True))
            return time.perf_counter() - start < budget_s

    with output as staging:
        model.learn(total_timesteps=max_decisions or 10**12, callback=Budget())
        train_s = time.perf_counter() - start - scoring_s  # the scorings during training are not training
        decisions = int(model.num_timesteps)
        record(decisions, evaluate(eval_episodes, validation=True))  # the last policy is a checkpoint too
        if "state" in best:  # else no score was a number (a policy that returned NaN): the last one
            model.policy.load_state_dict(best["state"])
        kept = best.get("decisions", decisions)
        kept_score = best["score"] if "state" in best else None  # JSON has no −inf
        final = evaluate(final_episodes, validation=False)
        record(kept, final, validation=False)
        result = {
            "algo": algo,
            "env_id": ENV_ID,
            "env_fields": {**fields, "rate_hz": rate},
            "num_envs": n,
            "seed": seed,
            "hyperparameters": {**settings.kwargs, "gamma": gamma(rate)},
            "minutes_budget": minutes,
            "decisions": decisions,
            "kept_decisions": kept,
            "kept_validation_score": kept_score,
            "train_wall_s": train_s,
            "decisions_per_s": decisions / train_s if train_s > 0 else math.nan,
            "wall_s": time.perf_counter() - start,
            "load_average": list(os.getloadavg()),
            "cpu_count": os.cpu_count(),
            "benchmark": final.as_dict(),
            "score": final.score,
            "held": final.held,
            "episodes": len(final.episodes),
            "return_per_step": final.return_per_step,
            "mean_abs_error_mm": final.mean_abs_error_mm,
        }
        model.save(staging / "model.zip")
        write_json_atomic(staging / "result.json", result)
        write_csv_atomic(staging / "curve.csv", {k: _column(curve, k) for k in curve[0]})
        figure = _figure(curve, label, rate, result["decisions_per_s"])
        save_figure_atomic(figure, staging / "learning_curve.png", dpi=120)
        import matplotlib.pyplot as plt

        plt.close(figure)
    return result


def _column(curve: list[dict[str, float]], key: str):
    import numpy as np

    return np.array([row[key] for row in curve])


def _figure(curve: list[dict[str, float]], label: str, rate_hz: float, decisions_per_s: float):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    checkpoints = [row for row in curve if row["validation"]]
    ax.plot(
        [row["decisions"] / 1e6 for row in checkpoints],
        [row["score"] for row in checkpoints],
        "o-",
        ms=3,
        label=f"{label}, validation episodes",
    )
    final = curve[-1]
    ax.plot(final["decisions"] / 1e6, final["score"], "s", color="C3", label="the kept checkpoint, benchmark episodes")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="LQR (1 by definition)")
    ax.axhline(0.95, color="r", lw=0.8, ls=":", label="target 0.95")
    ax.set_xlabel(f"decisions trained [millions] ({decisions_per_s:.0f} decisions/s)")
    ax.set_ylabel("benchmark score (random 0, LQR 1) [-]")
    ax.set_ylim(-0.1, 1.1)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"{label} on maglev/Levitation-v0 at {rate_hz:g} Hz")
    fig.tight_layout()
    return fig


def _check(algo, minutes, max_decisions, eval_every, eval_episodes, final_episodes, envs) -> None:
    """Each option, or a ConfigError naming it and what is allowed."""
    from maglev.gym.benchmark import EPISODE_SEEDS

    if algo not in ALGOS:
        raise ConfigError(f"--algo {algo!r}: must be one of {', '.join(ALGOS)}")
    if not (isinstance(minutes, (int, float)) and math.isfinite(minutes) and 0 < minutes <= 24 * 60):
        raise ConfigError(f"--minutes {minutes!r}: must be a number of minutes in (0, 1440]")
    for name, value in (("--max-decisions", max_decisions), ("--eval-every", eval_every), ("--envs", envs)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ConfigError(f"{name} {value!r}: must be a whole number ≥ 1")
    top = len(EPISODE_SEEDS)
    for name, value in (("--eval-episodes", eval_episodes), ("--final-episodes", final_episodes)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= top):
            raise ConfigError(f"{name} {value!r}: must be a whole number in [1, {top}]")


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line (``prog: error: …``), exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="python -m maglev.gym.train",
        description="Train a Stable-Baselines3 policy on maglev/Levitation-v0 (the batched environment) and "
        "score it on maglev.gym.benchmark's episodes.",
    )
    parser.add_argument("--algo", required=True, help=f"one of {', '.join(ALGOS)}")
    parser.add_argument("--minutes", type=float, required=True, help="the wall-time budget [min], scorings included")
    parser.add_argument("--out", type=Path, required=True, help="the results directory (new or empty)")
    parser.add_argument("--seed", type=int, default=0, help="the members' first seeds and SB3's (default 0)")
    parser.add_argument("--envs", type=int, default=None, help="members stepped at once (default: the algorithm's)")
    parser.add_argument("--max-decisions", type=int, default=None, help="stop after this many decisions, too")
    parser.add_argument("--eval-every", type=int, default=100_000, help="decisions between scorings")
    parser.add_argument("--eval-episodes", type=int, default=5, help="benchmark episodes per scoring during training")
    parser.add_argument("--final-episodes", type=int, default=None, help="benchmark episodes at the end (default 10)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result = train(
            args.algo,
            args.minutes,
            args.out,
            seed=args.seed,
            max_decisions=args.max_decisions,
            eval_every=args.eval_every,
            eval_episodes=args.eval_episodes,
            final_episodes=args.final_episodes,
            envs=args.envs,
            progress=lambda line: print(line, file=sys.stderr, flush=True),
        )
    except ConfigError as error:
        print(f"python -m maglev.gym.train: error: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("python -m maglev.gym.train: interrupted; nothing was written", file=sys.stderr)
        return 130
    print(
        f"{result['algo'].upper()}: score {result['score']:.3f}, held {result['held']}/{result['episodes']}, "
        f"{result['decisions']} decisions at {result['decisions_per_s']:.0f}/s; wrote {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
