"""A recipe that teaches Stable-Baselines3's PPO to levitate the ball (``pip install -e '.[rl]'``).

Training: ``maglev/Levitation-v0`` at ``rate_hz=250`` (a decision every 4 ms, the physics at
1 kHz underneath: a 2 s episode is 500 decisions), the default observation (4 frames of
measurements and commands), the default shaped reward, actions on [−1, 1], levitating starts
within ±1 mm of the set-point moving at up to ±20 mm/s.  PPO's hyper-parameters are
``HYPERPARAMETERS`` below (SB3's defaults but for the rollout length, the batch, the initial
exploration σ, and a learning rate that decays linearly with the wall time, to 5 % at the end of
the budget).

Evaluation (the score ``docs/gym.md`` quotes): ``EVAL_EPISODES`` seeded episodes of
``maglev/Levitation-v0`` at the same rate with today's reward (``reward="legacy"``, so the
numbers compare with LQR's 0.973), the policy deterministic; an episode counts as held when it
runs its 2 s with the ball up, and its score is ``Episode.return_per_step``.  The target: 10 of 10
held with R/N ≥ 0.95, within 30 minutes of training on 2 cores.

Run: ``python -m benchmarks.train_rl --out runs/rl [--minutes 30] [--seed 0]``.  It stops by
itself after ``--minutes`` of training (or ``--steps``), and writes into ``--out``:
``curve.csv`` (the evaluations during training), ``learning_curve.png``, ``result.json`` (the
final evaluation, the hyper-parameters, the wall time), ``model.zip`` and ``log.txt``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path

import numpy as np

ENV_ID = "maglev/Levitation-v0"
#: the training environment's options (everything else: Levitation-v0's defaults)
TRAIN_FIELDS = {"rate_hz": 250.0, "initial_offset_mm": 1.0, "initial_velocity_mm_s": 20.0}
#: the evaluation's: the same plant and rate, scored with today's reward
EVAL_FIELDS = {"rate_hz": 250.0, "reward": "legacy"}
EVAL_EPISODES = 10
EVAL_SEEDS = range(10_000, 10_000 + EVAL_EPISODES)
N_ENVS = 8
HYPERPARAMETERS = {
    "n_steps": 256,  # per environment: 2 048 decisions a rollout
    "batch_size": 256,
    "n_epochs": 10,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
    "learning_rate": 3e-4,  # × max(0.05, 1 − t/budget), t the training's wall time
    "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -2.0},
}


def evaluate(model, seeds=EVAL_SEEDS) -> list:
    """The deterministic policy on the evaluation episodes: ``maglev.gym.Episode`` records."""
    import maglev.gym
    from maglev.gym import rollout

    env = maglev.gym.make(ENV_ID, **EVAL_FIELDS)

    def policy(observation):
        return model.predict(observation, deterministic=True)[0]

    return [rollout(env, policy, seed=seed) for seed in seeds]


def summary(episodes) -> dict:
    scores = [e.return_per_step for e in episodes]
    return {
        "held": sum(e.held for e in episodes),
        "episodes": len(episodes),
        "return_per_step_mean": float(np.mean(scores)),
        "return_per_step_min": float(np.min(scores)),
        "mean_abs_error_mm": float(np.mean([e.mean_abs_error_mm for e in episodes])),
    }


def train(out: Path, minutes: float, steps: int, seed: int, eval_every: int, fields: dict | None = None) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    import maglev.gym

    torch.set_num_threads(1)
    out.mkdir(parents=True, exist_ok=True)
    log = (out / "log.txt").open("w")

    def say(text: str) -> None:
        print(text, flush=True)
        log.write(text + "\n")
        log.flush()

    train_fields = TRAIN_FIELDS | (fields or {})
    venv = make_vec_env(lambda: maglev.gym.make(ENV_ID, **train_fields), n_envs=N_ENVS, seed=seed)
    params = dict(HYPERPARAMETERS)
    lr = params.pop("learning_rate")
    start = time.perf_counter()
    deadline = start + minutes * 60

    def learning_rate(_progress: float) -> float:
        return lr * max(0.05, 1.0 - (time.perf_counter() - start) / (minutes * 60))

    model = PPO("MlpPolicy", venv, learning_rate=learning_rate, seed=seed, verbose=0, **params)
    curve: list[dict] = []

    class Progress(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next_eval = 0

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_eval:
                self.next_eval += eval_every
                row = {"steps": self.num_timesteps, "wall_s": time.perf_counter() - start}
                row |= summary(evaluate(self.model, seeds=EVAL_SEEDS[:5]))
                losses = self.model.logger.name_to_value
                row["value_loss"] = float(losses.get("train/value_loss", float("nan")))
                curve.append(row)
                say(json.dumps(row))
            return time.perf_counter() < deadline

    model.learn(total_timesteps=steps, callback=Progress())
    wall = time.perf_counter() - start
    model.save(out / "model.zip")
    final = summary(episodes := evaluate(model))
    result = {
        "env_id": ENV_ID,
        "train_fields": train_fields,
        "eval_fields": EVAL_FIELDS,
        "n_envs": N_ENVS,
        "hyperparameters": HYPERPARAMETERS,
        "seed": seed,
        "steps": int(model.num_timesteps),
        "train_wall_s": wall,
        "cpu_count": os.cpu_count(),
        "final": final,
        "episodes": [
            {"seed": e.seed, "return_per_step": e.return_per_step, "held": e.held, "status": e.status} for e in episodes
        ],
        "target_met": final["held"] == EVAL_EPISODES and final["return_per_step_min"] >= 0.95,
    }
    say(json.dumps(result["final"]))
    _write(out, curve, result)
    return result


def _write(out: Path, curve: list[dict], result: dict) -> None:
    if curve:
        with (out / "curve.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(curve[0]))
            writer.writeheader()
            writer.writerows(curve)
    tmp = out / "result.json.tmp"
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(out / "result.json")
    if curve:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        minutes = [row["wall_s"] / 60 for row in curve]
        ax.plot(minutes, [row["return_per_step_mean"] for row in curve], label="PPO, mean of 5 episodes")
        ax.plot(minutes, [row["return_per_step_min"] for row in curve], ":", label="PPO, worst of 5")
        ax.axhline(0.973, color="k", lw=0.8, ls="--", label="LQR (0.973 at 1 kHz)")
        ax.axhline(0.95, color="r", lw=0.8, ls="--", label="target 0.95")
        ax.set_xlabel("training wall time [min] (2 shared cores)")
        ax.set_ylabel("return per step R/N (today's reward)")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
        ax.set_title("PPO on maglev/Levitation-v0 at 250 Hz")
        fig.tight_layout()
        fig.savefig(out / "learning_curve.png", dpi=120)
        plt.close(fig)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="results directory")
    parser.add_argument("--minutes", type=float, default=30.0, help="training wall-time budget [min]")
    parser.add_argument("--steps", type=int, default=6_000_000, help="most decisions to train for")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=100_000, help="decisions between evaluations")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=JSON",
        help="an EnvOptions field of the training environment, e.g. reward='{\"error_scale_mm\": 0.5}'",
    )
    args = parser.parse_args(argv)
    fields = {}
    for item in args.set:
        name, sep, value = item.partition("=")
        if not sep:
            parser.error(f"--set {item!r}: must be FIELD=JSON")
        try:
            fields[name] = json.loads(value)
        except json.JSONDecodeError as error:
            parser.error(f"--set {item!r}: the value is not JSON ({error})")
    return train(args.out, args.minutes, args.steps, args.seed, args.eval_every, fields)


if __name__ == "__main__":
    main()
