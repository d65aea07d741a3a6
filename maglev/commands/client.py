"""``maglev client``: any controller as the remote side of ``maglev serve`` (``maglev.sil.client``)."""

from __future__ import annotations

import argparse

from maglev.commands.options import add_run_options, run_overrides

HELP = "run a controller as the remote side of `maglev serve`"

#: the request's fields whose option is not --field-name (``maglev.sil.options.ClientOptions``)
OPTIONS = {"timeout_s": "--timeout"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from maglev.sil.options import CLIENT_TIMEOUT_S, DEFAULT_HOST, DEFAULT_PORT

    add_run_options(parser)
    parser.add_argument("--scenario", metavar="NAME", help="build the controller as this scenario's first variant does")
    parser.add_argument(
        "--host", default=DEFAULT_HOST, metavar="ADDRESS", help=f"the twin's address (default {DEFAULT_HOST})"
    )
    parser.add_argument(
        "--port", default=str(DEFAULT_PORT), metavar="P", help=f"the twin's UDP port (default {DEFAULT_PORT})"
    )
    parser.add_argument(
        "--timeout",
        default=f"{CLIENT_TIMEOUT_S:g}",
        metavar="S",
        help=f"give up after this long without the twin [s] (default {CLIENT_TIMEOUT_S:g})",
    )


def main(args: argparse.Namespace) -> int:
    from maglev.sil.client import client_command

    return client_command(
        run_overrides(args),
        scenario=args.scenario,
        host=args.host,
        port=args.port,  # text: the request (ClientOptions) parses and checks each
        timeout_s=args.timeout,
    )
