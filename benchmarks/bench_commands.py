"""The batch as a user sees it: whole ``maglev sweep`` commands, the vector environment under
random actions, and the single run's loop against the code before this work.

    grid         the 128-point grid (16 K_m × 8 R_c, EIMC servo 10 s, ideal sensor, 2 workers)
                 as two whole commands, ``--batch auto`` against ``--batch 1``, interleaved
                 ``--repeats`` times in this one run; their rows must be identical but for
                 ``wall_time_s``
    monte-carlo  the 1 000-plant Monte-Carlo (``bench_monte_carlo``'s) as whole commands, once each
    fixed        the same 128-point grid at 1 ms a run: what a command costs whatever its runs
    vector       the vector environment at N = 64 under uniform random actions over its action
                 space (resets included) against one environment under the same actions
    loop         ``bench_loop``'s servo run (60 s, EIMC) with this checkout's loop against the
                 loop of ``--base`` (a git commit, extracted to a temporary folder), interleaved
    batch        ``simulate_batch`` of 64 EIMC servo runs of 5 s (mismatched K_m) here and at ``--base``
    vector-base  the vector environment (N = 64, 1 000 uniform random steps) here and at ``--base``

Each prints its numbers and the machine's load (``os.getloadavg``): the machine may be shared,
so ratios are measured inside one run, interleaved.

Run: ``python -m benchmarks.bench_commands grid|monte-carlo|fixed|vector|loop|batch|vector-base [--repeats 2]``.
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import machine

ROOT = Path(__file__).resolve().parent.parent
KM = [6.5e-5 * (0.9 + 0.2 * i / 15) for i in range(16)]
RC = [10.0 * (0.8 + 0.4 * i / 7) for i in range(8)]


def grid_command(out: Path, batch: str, duration_s: float = 10.0) -> list[str]:
    """``maglev sweep`` of the 128-point grid, as a user types it."""
    km = ",".join(f"{v:.6g}" for v in KM)
    rc = ",".join(f"{v:.6g}" for v in RC)
    return [
        *("maglev", "sweep", "servo", "--controller", "eimc", "--grid", f"km={km}"),
        *("--grid", f"coil_resistance_ohm={rc}", "--duration", f"{duration_s:g}", "--set", "ideal_sensor=true"),
        *("--workers", "2", "--batch", batch, "--quiet", "--out", str(out)),
    ]


def monte_carlo_command(out: Path, batch: str) -> list[str]:
    spreads = ["mass_kg=±10%", "km=±10%", "coil_resistance_ohm=±20%", "inductance_H=±20%"]
    vary = [a for s in spreads for a in ("--vary", s)]
    return [
        *("maglev", "sweep", "servo", "--controller", "eimc", "--duration", "20", "--monte-carlo", "1000"),
        *vary,
        *("--workers", "2", "--batch", batch, "--quiet", "--out", str(out)),
    ]


def timed(command: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, cwd=tempfile.gettempdir())
    return time.perf_counter() - start


def rows(out: Path) -> list[dict]:
    with open(out / "sweep.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(f)]


def batched_against_one_by_one(make, repeats: int) -> dict:
    """Whole commands, ``--batch auto`` and ``--batch 1`` in turn, ``repeats`` times each."""
    work = Path(tempfile.mkdtemp(prefix="bench-commands-"))
    times: dict[str, list[float]] = {"auto": [], "1": []}
    loads = [os.getloadavg()[0]]
    try:
        for r in range(repeats):
            for batch in ("auto", "1") if r % 2 == 0 else ("1", "auto"):
                out = work / f"{batch}-{r}"
                times[batch].append(timed(make(out, batch)))
                loads.append(os.getloadavg()[0])
        same = rows(work / "auto-0") == rows(work / "1-0")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    auto, one = statistics.median(times["auto"]), statistics.median(times["1"])
    return {
        "batch_auto_s": times["auto"],
        "batch_1_s": times["1"],
        "ratio": one / auto,
        "rows_identical": same,
        "load_1min": loads,
    }


def vector_ratio(steps: int = 2000, n: int = 64, seed: int = 0) -> dict:
    """Env-steps per second of the vector environment (N members) and of one environment, both
    under uniform random actions over the action space (so balls are lost and reset)."""
    import gymnasium

    import maglev.gym  # noqa: F401  registers the ids

    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, n, 1))
    vector = gymnasium.make_vec("maglev/Levitation-v0", num_envs=n, vectorization_mode="vector_entry_point")
    single = gymnasium.make("maglev/Levitation-v0")
    rates: dict[str, list[float]] = {"vector": [], "single": []}
    resets = 0
    for _ in range(2):  # interleaved: vector, single, vector, single
        vector.reset(seed=seed)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = vector.step(action)
            resets += int((terminated | truncated).sum())
        rates["vector"].append(steps * n / (time.perf_counter() - start))
        single.reset(seed=seed)
        flat = actions[: steps // 4].reshape(-1, 1)
        start = time.perf_counter()
        for action in flat:
            _, _, terminated, truncated, _ = single.step(action)
            if terminated or truncated:
                single.reset()
        rates["single"].append(len(flat) / (time.perf_counter() - start))
    vector.close()
    v, s = statistics.median(rates["vector"]), statistics.median(rates["single"])
    return {"vector_steps_per_s": v, "single_steps_per_s": s, "ratio": v / s, "resets": resets // 2, "n": n}


LOOP_TIMING = """
import time
import maglev
assert maglev.__file__.startswith({folder!r}), maglev.__file__
from maglev.sim.config import RunConfig
from maglev.sim.runner import prepare, run
best = []
for _ in range({repeats}):
    ready = prepare(RunConfig(controller="eimc", duration_s=60.0))
    start = time.perf_counter()
    run(ready, progress=False)
    best.append(time.perf_counter() - start)
print(min(best))
"""


BATCH_TIMING = """
import time
import maglev
assert maglev.__file__.startswith({folder!r}), maglev.__file__
from maglev.sim.batch import simulate_batch
from maglev.sim.config import RunConfig
from maglev.sim.runner import prepare
best = []
for _ in range({repeats}):
    ready = [prepare(RunConfig(controller="eimc", duration_s=5.0, seed=s, km=6.5e-5 * (0.9 + 0.2 * s / 63)))
             for s in range(64)]
    start = time.perf_counter()
    simulate_batch(ready)
    best.append(time.perf_counter() - start)
print(min(best))
"""


VECTOR_TIMING = """
import time
import maglev
assert maglev.__file__.startswith({folder!r}), maglev.__file__
import gymnasium
import numpy as np
import maglev.gym
n, steps = 64, 1000
actions = np.random.default_rng(0).uniform(-1.0, 1.0, (steps, n, 1))
vector = gymnasium.make_vec("maglev/Levitation-v0", num_envs=n, vectorization_mode="vector_entry_point")
best = []
for _ in range({repeats}):
    vector.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        vector.step(action)
    best.append(time.perf_counter() - start)
print(min(best))
"""


def loop_against(base: str, rounds: int = 3, repeats: int = 2, timing: str = LOOP_TIMING) -> dict:
    """The servo run's loop (60 s, EIMC: ``bench_loop``'s; or ``timing``'s code) in this
    checkout and at ``base``, each in its own interpreter, interleaved ``rounds`` times: the
    ratio of their best times."""
    folder = Path(tempfile.mkdtemp(prefix="bench-base-"))
    try:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", base], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
        for built in (ROOT / "twin").glob("_electromagnet*.so"):  # the plugin, built in place (its C is the same)
            shutil.copy2(built, folder / "twin" / built.name)
        times: dict[str, list[float]] = {"now": [], "base": []}
        for _ in range(rounds):
            for name, path in (("now", ROOT), ("base", folder)):
                env = os.environ | {"PYTHONPATH": str(path)}
                code = timing.format(repeats=repeats, folder=str(path))
                found = subprocess.run([sys.executable, "-c", code], env=env, cwd=path, capture_output=True, text=True)
                found.check_returncode()
                times[name].append(float(found.stdout.strip().splitlines()[-1]))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    now, then = min(times["now"]), min(times["base"])
    return {"now_s": times["now"], "base_s": times["base"], "base_over_now": then / now, "base": base}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["grid", "monte-carlo", "fixed", "vector", "loop", "batch", "vector-base"])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--base", default="40e8c6e", help="the commit the loop is compared with")
    args = parser.parse_args(argv)
    print(machine(), f"load {os.getloadavg()[0]:.1f}")
    if args.what == "grid":
        out = batched_against_one_by_one(grid_command, args.repeats)
    elif args.what == "fixed":
        out = batched_against_one_by_one(lambda o, b: grid_command(o, b, 0.001), args.repeats)
    elif args.what == "monte-carlo":
        out = batched_against_one_by_one(monte_carlo_command, 1)
    elif args.what == "vector":
        out = vector_ratio()
    elif args.what == "batch":
        out = loop_against(args.base, timing=BATCH_TIMING)
    elif args.what == "vector-base":
        out = loop_against(args.base, timing=VECTOR_TIMING)
    else:
        out = loop_against(args.base)
    print(out)
    return out


if __name__ == "__main__":
    main()
