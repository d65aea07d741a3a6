"""The batch's speed and memory, each as a ratio measured in this one process.

- Loop: ball-ticks per second of ``sim.batch.simulate_batch`` (N members of the EIMC servo
  from the post, each its own seed) against today's single run loop (``sim.runner.run``) on
  the same scenario, for N = 1, 16, 64, 256, with runs of 5 s and of 20 s (the Monte-Carlo's:
  the first ~0.2 s on the post, where each member steps alone, weigh less in a longer run).
  Only the simulation is timed (the controllers are designed before); the single loop is
  timed before and after the batches, and the ratio uses the faster of the two (the
  conservative one on a machine whose load changes).
- Vector environment: env-steps per second of ``make_vec("maglev/Levitation-v0", N,
  vectorization_mode="vector_entry_point")`` against one ``Levitation-v0`` and against
  ``SyncVectorEnv`` of N (and of its two ways of stepping, ``batched=True`` and ``False``,
  whose crossover sets ``maglev.gym.vector.BATCHED_FROM``), every member replaying the PIV
  policy's actions on its seeded episode (``benchmarks.bench_gym.piv_actions``), so no episode
  ends in the timed window;
  for the default interface and for ``maglev.gym.LEGACY``.
- Memory: the peak resident set of a child process that runs 256 members of the servo, and
  of one that runs two 250-point Monte-Carlo tasks in a row, as a sweep worker does.

Run: ``python -m benchmarks.bench_batch`` (``--quick`` for shorter runs, ``--json`` for the numbers).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time

import gymnasium
import numpy as np

import maglev.gym  # noqa: F401  (registers the ids)
from benchmarks.bench_gym import legacy_actions, piv_actions
from benchmarks.common import machine
from maglev.gym import LEGACY
from maglev.sim.batch import simulate_batch
from maglev.sim.config import RunConfig
from maglev.sim.runner import prepare, run

ENV_ID = "maglev/Levitation-v0"
SIZES = (1, 16, 64, 256)
VECTOR_SIZES = (2, 4, 8, 16, 64)


def servo(seed: int, duration_s: float) -> RunConfig:
    return RunConfig(duration_s=duration_s, seed=seed)


def single_ticks_per_s(duration_s: float, repeats: int = 3) -> float:
    """The best of ``repeats`` single runs' ticks per second (its simulation only)."""
    best = 0.0
    for r in range(repeats):
        result = run(prepare(servo(r, duration_s)), progress=False)
        best = max(best, len(result.trace) / result.wall_time_s)
    return best


def batch_ticks_per_s(n: int, duration_s: float) -> tuple[float, float]:
    """(ball-ticks per second of one batch of ``n`` members' lock-step loop, the seconds
    ``simulate_batch`` took besides: building the batch model, splitting the traces)."""
    prepared = [prepare(servo(i, duration_s)) for i in range(n)]
    start = time.perf_counter()
    results = simulate_batch(prepared)
    wall = time.perf_counter() - start
    loop = sum(r.wall_time_s for r in results)
    return sum(len(r.trace) for r in results) / loop, wall - loop


def physics_us_per_ball_step(n: int, steps: int = 1000) -> float:
    """µs per ball of one ``mj_step`` of an n-member batch model (n = 0: the one-ball model),
    free flight near the set-point, collision detection off: the floor under the loop's ratio."""
    import mujoco

    from maglev.twin.batch import batch_model
    from maglev.twin.contact import CONTACT_BIT
    from maglev.twin.model import load_model

    model = load_model() if n == 0 else batch_model([{}] * n)
    model.opt.disableflags |= CONTACT_BIT
    data = mujoco.MjData(model)
    data.qpos[:], data.act[:], data.ctrl[:] = 0.009, 1.3, 14.3
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return (time.perf_counter() - start) / steps / max(n, 1) * 1e6


def env_steps_per_s(env, actions: np.ndarray, members: int, seed) -> float:
    """Env-steps per second of ``env`` (a VectorEnv of ``members``, or one env) replaying ``actions``."""
    env.reset(seed=seed)
    batch = np.repeat(actions[:, None, :], members, axis=1) if members else actions
    step = env.step
    start = time.perf_counter()
    for action in batch:
        step(action)
    return len(batch) * max(members, 1) / (time.perf_counter() - start)


#: the vector environment's interfaces measured: the default, and maglev.gym.LEGACY (its actions in amperes)
INTERFACES = {"default": {}, "legacy": dict(LEGACY)}


def vector_rates(steps: int) -> dict:
    """Per interface: one environment's steps per second, and per N the native vector
    environment's and ``SyncVectorEnv``'s env-steps per second."""
    default_actions = piv_actions(0, steps)
    out: dict = {}
    for name, fields in INTERFACES.items():
        actions = legacy_actions(default_actions) if name == "legacy" else default_actions
        settings = fields | {"episode_s": steps / 1000 + 1.0}
        single = env_steps_per_s(gymnasium.make(ENV_ID, **settings), actions, 0, 0)
        rows: dict = {"single_steps_per_s": single, "sizes": {}}
        for n in VECTOR_SIZES:
            rates = {}
            for path, batched in (("native", None), ("batched", True), ("each", False)):
                native = gymnasium.make_vec(
                    ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", batched=batched, **settings
                )
                rates[path] = env_steps_per_s(native, actions, n, [0] * n)
                native.close()
            sync = gymnasium.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", **settings)
            sync_steps = max(200, steps // max(1, n // 4))
            sync_rate = env_steps_per_s(sync, actions[:sync_steps], n, [0] * n)
            sync.close()
            rate = rates["native"]
            rows["sizes"][n] = {
                "native_steps_per_s": rate,
                "batched_steps_per_s": rates["batched"],
                "each_steps_per_s": rates["each"],
                "sync_steps_per_s": sync_rate,
                "vs_single": rate / single,
                "vs_sync": rate / sync_rate,
            }
        out[name] = rows
    return out


def peak_rss_mb(members: int, duration_s: float) -> float:
    """The peak resident set [MB] of a child process that runs ``members`` members of the servo.

    Read as the child's ``VmHWM`` (its address space's high-water mark, new at ``exec``), not
    ``ru_maxrss``, which a child keeps from before its ``exec``: the forked copy of this
    process, whose own peak it would report."""
    code = (
        "from benchmarks.bench_batch import servo\n"
        "from maglev.sim.batch import simulate_batch\n"
        f"results = simulate_batch([servo(i, {duration_s!r}) for i in range({members})])\n"
        "print(next(line.split()[1] for line in open('/proc/self/status') if line.startswith('VmHWM:')))\n"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root)
    return int(out.stdout.split()[-1]) / 1024  # kB


def worker_peak_rss_mb(points: int = 250, duration_s: float = 20.0) -> float:
    """The peak resident set [MB] of a child that runs two tasks of ``points`` Monte-Carlo
    points one after the other, as a sweep worker does (``maglev.sweep.batch.run_points``):
    the second must start from the memory the first freed."""
    code = (
        "from benchmarks.bench_monte_carlo import points\n"
        "from maglev.sweep.batch import run_points\n"
        "from maglev.sweep.execution import MIN_BATCH\n"
        f"base, todo = points({2 * points}, {duration_s!r})\n"
        "items = list(enumerate(todo))\n"
        f"for task in (items[:{points}], items[{points}:]):\n"
        "    run_points('servo', base, task, 0, MIN_BATCH)\n"
        "print(next(line.split()[1] for line in open('/proc/self/status') if line.startswith('VmHWM:')))\n"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root)
    return int(out.stdout.split()[-1]) / 1024  # kB


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    durations = (2.0,) if quick else (5.0, 20.0)
    load = os.getloadavg()
    print(f"machine: {machine()}; load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    loops: dict = {}
    for duration in durations:
        before = single_ticks_per_s(duration)
        batched = {n: batch_ticks_per_s(n, duration) for n in SIZES}
        after = single_ticks_per_s(duration)
        single = max(before, after)
        loops[duration] = {"single_ticks_per_s": single, "batch_ball_ticks_per_s": batched}
        print(f"\nrun loop, EIMC servo from the post, {duration:g} s a run:")
        print(f"  single loop: {before:,.0f} ticks/s before, {after:,.0f} after (ratios against {single:,.0f})")
        for n, (rate, build) in batched.items():
            print(
                f"  batch N = {n:>3}: {rate:>10,.0f} ball-ticks/s  = {rate / single:5.2f}× the single loop "
                f"(+ {build:.2f} s to build the model and split the traces)"
            )
    alone = physics_us_per_ball_step(0, 5000)
    print(f"  physics alone (mj_step): one ball {alone:.2f} µs a step; per ball of a batch:", end="")
    for n in SIZES[1:]:
        print(f"  N = {n}: {physics_us_per_ball_step(n):.2f} µs", end="")
    print()
    vector = vector_rates(1000 if quick else 3000)
    for name, rates in vector.items():
        print(
            f"\nvector environment ({ENV_ID}, {name} interface), one environment: "
            f"{rates['single_steps_per_s']:,.0f} steps/s"
        )
        for n, row in rates["sizes"].items():
            print(
                f"  N = {n:>2}: {row['native_steps_per_s']:>9,.0f} env-steps/s = {row['vs_single']:5.2f}× one env, "
                f"{row['vs_sync']:5.2f}× SyncVectorEnv ({row['sync_steps_per_s']:,.0f}); batched "
                f"{row['batched_steps_per_s']:,.0f}, one after the other {row['each_steps_per_s']:,.0f}"
            )
    memory = peak_rss_mb(256, durations[-1])
    print(f"\nmemory: 256 members of a {durations[-1]:g} s servo peak at {memory:,.0f} MB resident")
    worker = worker_peak_rss_mb(250, durations[-1])
    print(f"  a sweep worker's two tasks of 250 Monte-Carlo points ({durations[-1]:g} s) peak at {worker:,.0f} MB")
    print(f"own peak resident set: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:,.0f} MB")
    out = {
        "load_average": load,
        "loops": loops,
        "vector": vector,
        "rss_256_mb": memory,
        "worker_rss_mb": worker,
    }
    if "--json" in argv:
        print(json.dumps(out, default=str))
    return out


if __name__ == "__main__":
    main()
