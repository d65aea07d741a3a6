"""``maglev analyze``: the closed loop linearised — poles, margins, sensitivities, eq. (17)'s H∞
cost — with analysis.json, bode.png and sensitivity.png (``maglev.api.analyze``)."""

from __future__ import annotations

import argparse

from maglev.commands.options import add_run_options, print_json, run_overrides

HELP = "closed-loop poles, margins, sensitivities and eq. (17)'s H∞ cost"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_options(parser)
    parser.add_argument("--gap-mm", default=None, help="linearisation gap [mm] (default: the 9 mm set-point)")
    parser.add_argument(
        "--retune",
        action="store_true",
        help="EIMC: search K2 and λ for the most stable loop (minimum spectral radius)",
    )
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument(
        "--out", help="where analysis.json, bode.png, sensitivity.png go (default: a fresh runs/analyze/<time>/)"
    )


def request(args: argparse.Namespace):
    """The options' text parsed into an :class:`~maglev.request.AnalyzeRequest` (checked there)."""
    from maglev.request import AnalyzeRequest

    return AnalyzeRequest.of(
        settings=run_overrides(args), gap_mm=args.gap_mm, retune=args.retune, out_dir=args.out, force=args.force
    )


def main(args: argparse.Namespace) -> int:
    from maglev.api import execute_analyze

    result = execute_analyze(request(args))
    if args.json:
        print_json(result.summary)
    else:
        print(result.text)
        print(f"written to {result.out_dir}/ (analysis.json, bode.png, sensitivity.png)")
    return 0
