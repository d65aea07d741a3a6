"""``maglev report``: every scenario, the paper's claims against the twin, the figures; written
all or nothing into a fresh ``runs/report/<UTC time>/`` or ``--out``."""

from __future__ import annotations

import argparse

from maglev.commands.options import shows_progress

HELP = "run every scenario; write the figures and results.md"

#: the request's fields (``maglev.request.ReportRequest``) whose option is not --field-name
OPTIONS = {"controllers": "--controller"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", help="output directory (default: a fresh runs/report/<time>/)")
    parser.add_argument("--quick", action="store_true", help="short runs (minutes → seconds)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    parser.add_argument(
        "--controller",
        action="append",
        metavar="NAME",
        help="add this controller (a name or module:attr) to every comparison (repeatable)",
    )


def main(args: argparse.Namespace) -> int:
    from maglev.processes import signals_end_the_run
    from maglev.report import write_report

    with signals_end_the_run():  # SIGTERM and SIGHUP too remove the unfinished output
        path = write_report(
            args.out,
            force=args.force,
            quick_mode=args.quick,
            progress=shows_progress(args),
            controllers=args.controller or (),
        )
    print(f"report written to {path}")
    return 0
