"""``maglev run``: one scenario, its runs side by side; trace.csv, metrics.json and figure.png per
run, written all or nothing into a fresh ``runs/run/<scenario>/<UTC time>/`` or ``--out``."""

from __future__ import annotations

import argparse

from maglev.commands.options import add_run_options, run_overrides, shows_progress

HELP = "run a scenario; writes trace.csv, metrics.json, figure.png"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario name (see `maglev list`)")
    add_run_options(parser)
    parser.add_argument("--out", help="output directory (default: a fresh runs/run/<scenario>/<time>/)")
    parser.add_argument("--strict", action="store_true", help="exit 1 if any run lost the ball")
    parser.add_argument("--against", metavar="NAMES", help="also run these controllers (comma-separated), side by side")


def request(args: argparse.Namespace):
    """The options' text parsed into a :class:`~maglev.request.RunRequest` (checked there)."""
    from maglev.request import RunRequest

    return RunRequest.of(
        scenario=args.scenario,
        settings=run_overrides(args),
        against=[name.strip() for name in (args.against or "").split(",") if name.strip()],
        out_dir=args.out,
        force=args.force,
        progress=shows_progress(args),
    )


def main(args: argparse.Namespace) -> int:
    from maglev.api import execute_run
    from maglev.processes import signals_end_the_run

    with signals_end_the_run():  # SIGTERM and SIGHUP too remove the unfinished output
        outcome, out = execute_run(request(args))
    print(outcome.scenario.title)
    print(outcome.table())
    if outcome.combined:
        # the runs compared (regulatory: which λ rejects better), one phrase each
        words = {key: key.replace("_", " ").replace("iae", "IAE") for key in outcome.combined}
        print("compared: " + "; ".join(f"{words[key]}: {value}" for key, value in outcome.combined.items()))
    for variant, result, _ in outcome.runs:
        error = result.outcome.error
        if error:  # the controller's own exception, in one line; its traceback is in metrics.json
            print(
                f"{variant.label}: {result.outcome.status.value} at {result.outcome.t_end_s:.3f} s: "
                f"{error.get('type', '?')}: {' '.join(str(error.get('message', '')).split())}"
            )
    if len(outcome.runs) == 1:
        print(f"written to {out}/ (trace.csv, metrics.json, figure.png)")
    else:  # execute_run: each run in its variant's directory, the comparison beside them
        runs = ", ".join(f"{variant.slug}/" for variant, _, _ in outcome.runs)
        print(f"written to {out}/ (metrics.json, figure.png: the comparison; each run's trace.csv in {runs})")
    return 1 if args.strict and not all(r.outcome.status.ok for _, r, _ in outcome.runs) else 0
