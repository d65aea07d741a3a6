"""The Gymnasium environment's speed: steps per second of one environment (default options,
and today's ``maglev.gym.LEGACY`` ones) and of a vector environment on both cores, against the
run loop's own tick; and the time to render one ``rgb_array`` frame.

Every measurement replays the actions a PIV policy chose on the same seeded episode, so the
ball stays up, no episode ends inside the timed window, and the policy's own cost is left
out (it is measured separately).  Figures are medians of repeated runs after a warm-up; for
one environment the best run is printed too (on a shared machine the least disturbed one).

Run: ``python -m benchmarks.bench_gym`` (``--json`` for the numbers).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time

import gymnasium
import numpy as np

import maglev.gym  # registers the ids
from benchmarks.common import machine
from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A
from maglev.gym import LEGACY, ControllerPolicy, LevitationEnv
from maglev.sim.config import RunConfig
from maglev.sim.runner import run

ENV_ID = "maglev/Levitation-v0"
STEPS = 20_000  # 20 s at 1 kHz: one episode, no reset inside
SETTINGS = {"episode_s": STEPS / 1000 + 1.0}
EPISODE_STEPS = STEPS + 1000
RENDER_SIZES_PX = ((480, 360), (640, 480))
VECTOR_STEPS = 5_000
WORKERS = 2


def piv_actions(seed: int, steps: int = STEPS) -> np.ndarray:
    """The PIV policy's actions on the episode of ``seed``, shape (steps, 1)."""
    env = maglev.gym.make(ENV_ID, **SETTINGS)
    policy = ControllerPolicy(env, "piv")
    observation, _ = env.reset(seed=seed)
    policy.reset(observation)
    actions = np.empty((steps, 1))
    for k in range(steps):
        actions[k] = policy(observation)
        observation, _, terminated, truncated, _ = env.step(actions[k])
        assert not (terminated or truncated), "the benchmark episode must not end"
    env.close()
    return actions


def legacy_actions(actions: np.ndarray) -> np.ndarray:
    """The same commands in amperes (the default action a ∈ [−1, 1] is c + h·a on 0–3 A)."""
    low, high = CURRENT_COMMAND_LIMITS_A
    return (low + high) / 2 + (high - low) / 2 * actions


def _rates(steps: int, fn, repeats: int) -> dict[str, float]:
    """Median and best steps per second of ``fn`` (``steps`` steps a call), after a warm-up call."""
    fn()
    walls = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - start)
    return {"median": steps / statistics.median(walls), "best": steps / min(walls)}


def single_steps_per_s(env: gymnasium.Env, actions: np.ndarray, repeats: int = 7) -> dict[str, float]:
    """Steps per second of ``env`` replaying ``actions`` from the episode of seed 0."""

    def go():
        env.reset(seed=0)
        step = env.step
        for action in actions:
            step(action)

    return _rates(len(actions), go, repeats)


def policy_steps_per_s(env: gymnasium.Env, steps: int = STEPS, repeats: int = 7) -> dict[str, float]:
    """Steps per second of ``env`` with the PIV policy choosing each action."""
    policy = ControllerPolicy(env, "piv")

    def go():
        observation, _ = env.reset(seed=0)
        policy.reset(observation)
        step = env.step
        for _ in range(steps):
            observation = step(policy(observation))[0]

    return _rates(steps, go, repeats)


def vector_steps_per_s(mode: str, batch: np.ndarray, repeats: int = 3) -> float:
    """Environment steps per second (summed over the sub-environments) of a vector environment."""
    venv = gymnasium.make_vec(
        ENV_ID, num_envs=batch.shape[1], vectorization_mode=mode, max_episode_steps=EPISODE_STEPS, **SETTINGS
    )
    seeds = list(range(batch.shape[1]))
    walls = []
    try:
        for _ in range(repeats + 1):  # the first is the warm-up
            venv.reset(seed=seeds)
            start = time.perf_counter()
            for actions in batch:
                venv.step(actions)
            walls.append(time.perf_counter() - start)
    finally:
        venv.close()
    return batch.shape[0] * batch.shape[1] / statistics.median(walls[1:])


def sb3_steps_per_s(num_envs: int = 16, steps: int = 1000, repeats: int = 3) -> dict[str, float]:
    """Decisions per second through SB3's ``VecEnv`` protocol, uniform random actions (resets
    included, each run from the same seeds): ``maglev.gym.sb3_vec_env`` (the batched vector
    environment) against SB3's ``DummyVecEnv`` of single environments (``make_vec_env``'s)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from maglev.gym.sb3 import sb3_vec_env

    actions = np.random.default_rng(0).uniform(-1, 1, (steps, num_envs, 1)).astype(np.float32)
    makers = {
        "sb3_vec_env": lambda: sb3_vec_env(num_envs, monitor=False),
        "DummyVecEnv": lambda: DummyVecEnv([lambda: maglev.gym.make(ENV_ID) for _ in range(num_envs)]),
    }
    out = {}
    for name, make in makers.items():
        venv, walls = make(), []
        for _ in range(repeats + 1):  # the first is the warm-up
            venv.seed(0)
            venv.reset()
            start = time.perf_counter()
            for batch in actions:
                venv.step(batch)
            walls.append(time.perf_counter() - start)
        venv.close()
        out[name] = steps * num_envs / statistics.median(walls[1:])
    return out


def sb3_ppo_decisions_per_s(decisions: int = 32_768) -> dict[str, float]:
    """The recipe's PPO (``maglev.gym.train``'s settings) training for ``decisions`` on
    ``sb3_vec_env`` and on ``DummyVecEnv`` of single environments: decisions per second."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from maglev.gym.sb3 import sb3_vec_env
    from maglev.gym.train import ALGORITHMS, TRAIN_FIELDS, gamma

    torch.set_num_threads(1)
    settings = ALGORITHMS["ppo"]
    n = settings.envs
    makers = {
        "sb3_vec_env": lambda: sb3_vec_env(n, seed=0, **TRAIN_FIELDS),
        "DummyVecEnv": lambda: VecMonitor(DummyVecEnv([lambda: maglev.gym.make(ENV_ID, **TRAIN_FIELDS)] * n)),
    }
    out = {}
    for name, make in makers.items():
        model = PPO("MlpPolicy", make(), gamma=gamma(1000.0), seed=0, device="cpu", **settings.kwargs)
        start = time.perf_counter()
        model.learn(decisions)
        out[name] = model.num_timesteps / (time.perf_counter() - start)
    return out


_WORKER: dict = {}


def _worker_init(actions: np.ndarray) -> None:
    _WORKER["env"] = maglev.gym.make(ENV_ID, **SETTINGS)
    _WORKER["actions"] = actions


def _worker_run(_) -> tuple[float, float]:
    env, actions = _WORKER["env"], _WORKER["actions"]
    env.reset(seed=0)
    start = time.perf_counter()  # CLOCK_MONOTONIC: one clock for every process
    for action in actions:
        env.step(action)
    return start, time.perf_counter()


def processes_steps_per_s(actions: np.ndarray, repeats: int = 3) -> float:
    """Steps per second summed over ``WORKERS`` processes that each step their own environment
    (no exchange per step): what both cores give when nothing crosses a process per step."""
    import multiprocessing

    rates = []
    with multiprocessing.get_context("fork").Pool(WORKERS, initializer=_worker_init, initargs=(actions,)) as pool:
        for _ in range(repeats + 1):  # the first is the warm-up
            spans = pool.map(_worker_run, range(WORKERS), chunksize=1)
            wall = max(end for _, end in spans) - min(start for start, _ in spans)
            rates.append(WORKERS * len(actions) / wall)
    return statistics.median(rates[1:])


def reset_ms(env_id: str, repeats: int = 50) -> float:
    env = gymnasium.make(env_id)
    env.reset(seed=0)
    start = time.perf_counter()
    for seed in range(repeats):
        env.reset(seed=seed)
    return (time.perf_counter() - start) / repeats * 1e3


RENDER = """
import json, sys, time, numpy as np, gymnasium as gym, maglev.gym
width, height = int(sys.argv[1]), int(sys.argv[2])
env = gym.make("maglev/Levitation-v0", render_mode="rgb_array", render_width_px=width, render_height_px=height)
env.reset(seed=0)
env.render()  # the context and the renderer: once
walls = []
for _ in range(30):
    env.step(np.zeros(1))
    start = time.perf_counter()
    env.render()
    walls.append(time.perf_counter() - start)
print(json.dumps({"median_ms": float(np.median(walls)) * 1e3, "best_ms": min(walls) * 1e3}))
"""


def render_ms(width_px: int, height_px: int) -> dict[str, float] | str:
    """One ``rgb_array`` frame's time [ms] (median, best of 30), in a process of its own
    (``MUJOCO_GL=egl`` before mujoco is imported); the reason when no OpenGL context starts."""
    proc = subprocess.run(
        [sys.executable, "-c", RENDER, str(width_px), str(height_px)],
        capture_output=True,
        text=True,
        timeout=300,
        env=os.environ | {"MUJOCO_GL": "egl"},
    )
    if proc.returncode:
        return proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"exit {proc.returncode}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def loop_ticks_per_s(repeats: int = 7) -> dict[str, float]:
    """The run loop's ticks per second on a 20 s PIV set-point run (``simulate``, no Gymnasium)."""
    config = RunConfig(controller="piv", reference="setpoint", initial="levitating", duration_s=STEPS / 1000)
    run(config, progress=False)
    walls = [run(config, progress=False).wall_time_s for _ in range(repeats)]
    return {"median": config.samples / statistics.median(walls), "best": config.samples / min(walls)}


def main() -> dict:
    print(f"machine: {machine()}, gymnasium {gymnasium.__version__}")
    actions = piv_actions(0)
    raw = LevitationEnv(**SETTINGS)
    made = maglev.gym.make(ENV_ID, **SETTINGS)
    legacy = maglev.gym.make(ENV_ID, **SETTINGS, **LEGACY)
    result = {
        "raw_env_steps_per_s": single_steps_per_s(raw, actions),
        "made_env_steps_per_s": single_steps_per_s(made, actions),
        "made_legacy_env_steps_per_s": single_steps_per_s(legacy, legacy_actions(actions)),
        "made_env_with_piv_policy_steps_per_s": policy_steps_per_s(made),
        "run_loop_ticks_per_s": loop_ticks_per_s(),
        "reset_ms": {"Levitation-v0": reset_ms(ENV_ID), "LevitationServo-v0": reset_ms("maglev/LevitationServo-v0")},
    }
    batch = np.stack([actions[:VECTOR_STEPS]] + [piv_actions(seed, VECTOR_STEPS) for seed in range(1, WORKERS)], axis=1)
    result["sync_vector_steps_per_s"] = vector_steps_per_s("sync", batch)
    result["async_vector_steps_per_s"] = vector_steps_per_s("async", batch)
    result["independent_processes_steps_per_s"] = processes_steps_per_s(actions[:VECTOR_STEPS])
    result["render_ms"] = {f"{w}x{h}": render_ms(w, h) for w, h in RENDER_SIZES_PX}
    single = result["made_env_steps_per_s"]["median"]
    for label, key in (
        ("one environment, raw LevitationEnv:    ", "raw_env_steps_per_s"),
        ("one environment, gymnasium.make:       ", "made_env_steps_per_s"),
        ("  with today's options (LEGACY):       ", "made_legacy_env_steps_per_s"),
        ("  with the PIV policy choosing actions:", "made_env_with_piv_policy_steps_per_s"),
        ("  the run loop's own tick (simulate):  ", "run_loop_ticks_per_s"),
    ):
        rates = result[key]
        print(
            f"{label} {rates['median']:9.0f} per s (best {rates['best']:.0f}) = {rates['median'] / 1000:.0f}× "
            "real time at 1 kHz"
        )
    print(
        f"  target ≥ 30 000 steps/s; an environment step costs "
        f"{result['run_loop_ticks_per_s']['median'] / single:.2f} run-loop ticks"
    )
    for label, key in (
        (f"sync vector environment, {WORKERS} envs: ", "sync_vector_steps_per_s"),
        (f"async vector environment, {WORKERS} envs:", "async_vector_steps_per_s"),
        (f"{WORKERS} processes, one environment each:", "independent_processes_steps_per_s"),
    ):
        rate = result[key]
        print(f"{label} {rate:9.0f} env-steps/s = {rate / single:.2f}× one environment")
    print("reset: " + ", ".join(f"{k} {v:.2f} ms" for k, v in result["reset_ms"].items()))
    for size, frame in result["render_ms"].items():
        shown = frame if isinstance(frame, str) else f"{frame['median_ms']:.1f} ms (best {frame['best_ms']:.1f} ms)"
        print(f"rgb_array frame {size}: {shown}; target < 20 ms at 480x360")
    return result


def main_sb3() -> dict[str, float]:
    """``--sb3``: only the SB3 protocol's decisions per second (needs the ``[rl]`` extra)."""
    print(f"machine: {machine()}, load average {os.getloadavg()[0]:.2f}")
    rates = sb3_steps_per_s()
    print(
        f"SB3 VecEnv, 16 members, random actions (resets included): sb3_vec_env {rates['sb3_vec_env']:.0f} "
        f"decisions/s, DummyVecEnv {rates['DummyVecEnv']:.0f}: {rates['sb3_vec_env'] / rates['DummyVecEnv']:.2f}×"
    )
    ppo = sb3_ppo_decisions_per_s()
    print(
        f"the recipe's PPO training 32 768 decisions: on sb3_vec_env {ppo['sb3_vec_env']:.0f} decisions/s, on "
        f"DummyVecEnv {ppo['DummyVecEnv']:.0f}: {ppo['sb3_vec_env'] / ppo['DummyVecEnv']:.2f}×"
    )
    return rates | {f"ppo_{k}": v for k, v in ppo.items()}


if __name__ == "__main__":
    if "--sb3" in sys.argv:
        main_sb3()
        sys.exit(0)
    numbers = main()
    if "--json" in sys.argv:
        json.dump(numbers, sys.stdout, indent=2)
