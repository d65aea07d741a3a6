"""``maglev serve``: the twin in real time over UDP, for a controller in another process
(``maglev.sil.server``)."""

from __future__ import annotations

import argparse
from typing import Annotated

from pydantic import Field

from maglev.commands.options import POSITIVE, add_run_options, checked, run_overrides

HELP = "the twin in real time, for a controller in another process (UDP)"

#: a UDP port (0: any free one)
PORT = Annotated[int, Field(ge=0, le=65535)]
#: the longest wait for the other side [s]: a day (a socket's timeout takes no more sensibly)
MAX_TIMEOUT_S = 86400.0
TIMEOUT = Annotated[float, Field(gt=0, le=MAX_TIMEOUT_S, allow_inf_nan=False)]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from maglev.sil.options import DEFAULT_HOST, DEFAULT_PORT, PACES  # docs/sil.md

    parser.add_argument("scenario", help="scenario name (see `maglev list`)")
    add_run_options(parser)
    parser.add_argument(
        "--host", default=DEFAULT_HOST, metavar="ADDRESS", help=f"address to listen on (default {DEFAULT_HOST})"
    )
    parser.add_argument(
        "--port", default=str(DEFAULT_PORT), metavar="P", help=f"UDP port (default {DEFAULT_PORT}; 0: any free one)"
    )
    parser.add_argument("--allow-remote", action="store_true", help="allow a --host other than loopback")
    parser.add_argument(
        "--pace",
        choices=PACES,
        default="realtime",
        help="realtime, or none: lock-step, as fast as the controller answers",
    )
    parser.add_argument(
        "--deadline-ms",
        metavar="MS",
        help="real time: a reply's budget after its tick is sent [ms] (default 90 %% of the period)",
    )
    parser.add_argument(
        "--timeout",
        default="10",
        metavar="S",
        help="wait this long for a controller, and for a valid reply before it counts as lost [s]",
    )
    parser.add_argument("--out", help="output directory (default: a fresh runs/serve/<scenario>/<time>/)")
    parser.add_argument("--strict", action="store_true", help="exit 1 if the run's status is not ok")


def main(args: argparse.Namespace) -> int:
    from maglev.sil.command import serve_command

    return serve_command(
        args.scenario,
        lambda: run_overrides(args),  # after the bind: reading them imports the physics
        host=args.host,
        port=checked(PORT, args.port, "--port"),
        pace=args.pace,
        deadline_ms=checked(POSITIVE, args.deadline_ms, "--deadline-ms"),
        timeout_s=checked(TIMEOUT, args.timeout, "--timeout"),
        allow_remote=args.allow_remote,
        out=args.out,
        force=args.force,
        strict=args.strict,
    )
