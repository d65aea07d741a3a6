"""``maglev linearize``: the twin linearised at a gap, against eq. (31)/(32); ``--chain``: the
current-command → gap model a controller drives, at the control rate (``maglev.api.linearize``)."""

from __future__ import annotations

import argparse

from maglev.commands.options import parse_pairs, print_json

HELP = "linearise the twin at a gap and compare with eq. (31)/(32)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gap-mm", default="6", help="operating gap x_b0 [mm] (default 6, eq. 32)")
    parser.add_argument(
        "--chain",
        action="store_true",
        help="the current-command → gap model a controller drives (current loop and ZOH included)",
    )
    parser.add_argument("--rate", default="1000", help="with --chain: the control rate [Hz] (default 1000)")
    parser.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a plant constant or a term of the ladder (maglev config --schema), e.g. force_gap_offset_mm=0.3",
    )
    parser.add_argument("--json", action="store_true", help="print JSON")


#: the fields whose option is not ``--`` and the field's name with ``-`` (``maglev.request``)
OPTIONS = {"rate_hz": "--rate", "plant": "--set"}


def request(args: argparse.Namespace):
    """The options' text parsed into a :class:`~maglev.request.LinearizeRequest` (checked there)."""
    from maglev.request import LinearizeRequest

    return LinearizeRequest.of(gap_mm=args.gap_mm, chain=args.chain, rate_hz=args.rate, plant=parse_pairs(args.set))


def main(args: argparse.Namespace) -> int:
    from maglev.api import execute_linearize

    result = execute_linearize(request(args))
    if args.json:
        print_json(result.data)
    else:
        print(result.text)
    return 0
