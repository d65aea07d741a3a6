"""``maglev serve``: the twin in real time over UDP, for a controller in another process
(``maglev.sil.server``)."""

from __future__ import annotations

import argparse

from maglev.commands.options import add_run_options, run_overrides

HELP = "the twin in real time, for a controller in another process (UDP)"

#: the request's fields whose option is not --field-name (``maglev.sil.options.ServeOptions``)
OPTIONS = {"timeout_s": "--timeout", "rate_hz": "--rate"}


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
        port=args.port,  # text: the request (ServeOptions) parses and checks each
        pace=args.pace,
        deadline_ms=args.deadline_ms,
        timeout_s=args.timeout,
        allow_remote=args.allow_remote,
        out=args.out,
        force=args.force,
        strict=args.strict,
    )
