"""``maglev linearize``: the twin linearised at a gap, against eq. (31)/(32); ``--chain``: the
current-command → gap model a controller drives, at the control rate (``maglev.api.linearize``)."""

from __future__ import annotations

import argparse

from maglev.commands.options import print_json

HELP = "linearise the twin at a gap and compare with eq. (31)/(32)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gap-mm", default="6", help="operating gap x_b0 [mm] (default 6, eq. 32)")
    parser.add_argument(
        "--chain",
        action="store_true",
        help="the current-command → gap model a controller drives (current loop and ZOH included)",
    )
    parser.add_argument("--rate", default="1000", help="with --chain: the control rate [Hz] (default 1000)")
    parser.add_argument("--json", action="store_true", help="print JSON")


def main(args: argparse.Namespace) -> int:
    from maglev.api import checked_rate, linearize
    from maglev.sim.fields import GapMM, checked

    gap_mm = checked(GapMM, args.gap_mm, "--gap-mm")
    rate_hz = checked_rate(args.rate, "--rate") if args.chain else 1000.0
    result = linearize(gap_mm=gap_mm, chain=args.chain, rate_hz=rate_hz)
    if args.json:
        print_json(result.data)
    else:
        print(result.text)
    return 0
