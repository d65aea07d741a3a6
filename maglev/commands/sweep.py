"""``maglev sweep``: a scenario over a grid or Monte-Carlo draws, in parallel (``maglev.sweep``)."""

from __future__ import annotations

import argparse

from maglev.commands.options import add_run_options, run_overrides, shows_progress

HELP = "run a scenario over a grid or Monte-Carlo draws, in parallel"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario name (see `maglev list`)")
    add_run_options(parser)
    parser.add_argument("--grid", action="append", metavar="KEY=V1,V2,...", help="a swept setting (repeatable)")
    parser.add_argument("--monte-carlo", metavar="N", help="N random draws of the --vary settings")
    parser.add_argument("--vary", action="append", metavar="KEY=±P%", help="a setting drawn uniformly within ±P %%")
    parser.add_argument("--workers", metavar="N", help="local processes (default: the number of cores)")
    parser.add_argument("--dask", metavar="ADDRESS", help="run on this Dask distributed scheduler instead")
    parser.add_argument(
        "--batch",
        default="auto",
        metavar="N|auto",
        help="points a task runs as one batch, in lock-step in one MuJoCo model (same rows; at most "
        "the points' even share among the workers; auto: that share up to 256 a task, and a law's "
        "runs batched where a task has at least 16 of them, else a point a task)",
    )
    parser.add_argument("--sweep-seed", default="0", metavar="N", help="seed the per-run seeds derive from (≥ 0)")
    parser.add_argument("--out", help="output directory (default: a fresh runs/sweep/<scenario>/<time>/)")
    parser.add_argument(
        "--resume",
        metavar="DIR",
        help="go on with the sweep in DIR (the same command): run only the points it lacks or that failed",
    )


#: the fields whose option is not ``--`` and the field's name with ``-`` (``maglev.request``)
OPTIONS = {"settings": "--set"}


def request(args: argparse.Namespace):
    """The options' text parsed into a :class:`~maglev.sweep.plan.SweepRequest` (checked there)."""
    from maglev.sweep.plan import SweepRequest, parse_grid, parse_vary

    return SweepRequest.of(
        scenario=args.scenario,
        settings=run_overrides(args),
        grid=parse_grid(args.grid or []),
        vary=parse_vary(args.vary or []),
        monte_carlo=args.monte_carlo,
        workers=args.workers,
        batch=None if args.batch == "auto" else args.batch,
        dask=args.dask,
        sweep_seed=args.sweep_seed,
        out_dir=args.out,
        force=args.force,
        progress=shows_progress(args),
        resume=args.resume,
    )


def main(args: argparse.Namespace) -> int:
    from maglev.sweep import sweep_command

    return sweep_command(request(args))
