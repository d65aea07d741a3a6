"""The RL leaderboard of ``docs/gym.md``, in one command (``pip install -e '.[rl]'``).

    python -m benchmarks.leaderboard --out runs/leaderboard [--minutes 5] [--sac-minutes 30]

Trains PPO, SAC and TD3 with the package's recipe (``python -m maglev.gym.train``, each for its
wall-time budget: PPO and TD3 ``--minutes``, SAC ``--sac-minutes``: the issue's targets are PPO
at 0.95 within 5 minutes and SAC at 0.9 within 30), then scores each trained policy, LQR, PIV,
EIMC and uniform random actions with ``maglev.gym.benchmark`` on the nominal episodes and on
the three robustness variants (``declared`` randomisation, a 2 ms delay, 500 Hz).  Writes into
``--out`` (all or nothing): ``leaderboard.md`` (the table, with the machine and its load
average before and after), ``leaderboard.json`` (every result, episode by episode) and each
algorithm's recipe directory (``ppo/``, ``sac/``, ``td3/``: ``result.json``, the curve, the
model).  Measure it on an otherwise idle machine: decisions per second decide the outcome.
``--minutes 0.5 --episodes 3`` is a quick proof that the command works, not a result.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from benchmarks.common import machine

CONTROLLERS = ("lqr", "piv", "eimc", "random")


def run(out: Path, minutes: float, sac_minutes: float, episodes: int | None, algos: list[str], seed: int) -> dict:
    from maglev.gym import train
    from maglev.gym.benchmark import VARIANTS, benchmark_all
    from maglev.outputs import OutputDir, write_json_atomic, write_text_atomic

    output = OutputDir.claim("leaderboard", out)
    load_before = os.getloadavg()
    started = time.perf_counter()
    rows = []
    with output as staging:
        policies: list[tuple[str, object, dict | None]] = []
        for algo in algos:
            budget = sac_minutes if algo == "sac" else minutes
            print(f"training {algo.upper()} for {budget:g} min …", file=sys.stderr, flush=True)
            result = train.train(
                algo,
                budget,
                staging / algo,
                seed=seed,
                final_episodes=episodes,
                progress=lambda line: print(line, file=sys.stderr, flush=True),
            )
            policies.append((algo.upper(), train.load(staging / algo), result))
        policies += [(name, name, None) for name in CONTROLLERS]
        for label, policy, result in policies:
            print(f"scoring {label} …", file=sys.stderr, flush=True)
            scores = benchmark_all(policy, episodes=episodes)
            rows.append(
                {
                    "policy": scores["nominal"].policy,
                    "minutes": result["train_wall_s"] / 60 if result else None,
                    "decisions": result["decisions"] if result else None,
                    "decisions_per_s": result["decisions_per_s"] if result else None,
                    "variants": {v: r.as_dict() for v, r in scores.items()},
                }
            )
        board = {
            "machine": machine(),
            "load_average_before": list(load_before),
            "load_average_after": list(os.getloadavg()),
            "wall_s": time.perf_counter() - started,
            "command": " ".join(["python -m benchmarks.leaderboard", *sys.argv[1:]]),
            "variants": list(VARIANTS),
            "rows": rows,
        }
        write_json_atomic(staging / "leaderboard.json", board)
        write_text_atomic(staging / "leaderboard.md", table(board))
    print(table(board))
    return board


def table(board: dict) -> str:
    """The leaderboard as a Markdown table: score (held/episodes) per variant."""
    variants = board["variants"]
    head = "| policy | minutes | decisions | decisions/s | " + " | ".join(variants) + " |"
    lines = [head, "|" + "---|" * (4 + len(variants))]
    for row in board["rows"]:

        def cell(value, fmt):
            return "" if value is None else format(value, fmt)

        scores = []
        for v in variants:
            r = row["variants"][v]
            scores.append(f"{r['score']:.3f} ({r['held']}/{r['episodes']})")
        lines.append(
            f"| {row['policy']} | {cell(row['minutes'], '.1f')} | {cell(row['decisions'], ',d')} | "
            f"{cell(row['decisions_per_s'], ',.0f')} | " + " | ".join(scores) + " |"
        )
    before = ", ".join(f"{x:.2f}" for x in board["load_average_before"])
    after = ", ".join(f"{x:.2f}" for x in board["load_average_after"])
    lines += [
        "",
        "score: (R/N − R/N_random)/(R/N_LQR − R/N_random) on each variant's episodes (random 0, LQR 1); "
        "(held/episodes): held within 0.5 mm of the set-point over the last second; minutes and decisions/s: "
        "the training's own, its scorings left out.",
        f"{board['machine']}; load average before {before}, after {after}; `{board['command']}`, "
        f"{board['wall_s'] / 60:.1f} min in all.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="results directory (new or empty)")
    parser.add_argument("--minutes", type=float, default=5.0, help="PPO's and TD3's training budget [min]")
    parser.add_argument("--sac-minutes", type=float, default=30.0, help="SAC's training budget [min]")
    parser.add_argument("--episodes", type=int, default=None, help="benchmark episodes per variant (default 10)")
    parser.add_argument("--algos", default="ppo,sac,td3", help="the recipe's algorithms, comma-separated")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    algos = [a for a in args.algos.split(",") if a]
    return run(args.out, args.minutes, args.sac_minutes, args.episodes, algos, args.seed)


if __name__ == "__main__":
    from maglev.sim.errors import ConfigError

    try:
        main()
    except ConfigError as error:
        sys.exit(f"python -m benchmarks.leaderboard: error: {' '.join(str(error).split())}")
