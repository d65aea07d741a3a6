"""``maglev view``: a scenario in 3D with meshcat, live or replayed, or a run directory replayed
(``maglev.view``)."""

from __future__ import annotations

import argparse

from maglev.commands.options import add_run_options, run_overrides, shows_progress

HELP = "watch a scenario in 3D (meshcat), live or replayed; export HTML"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario name (see `maglev list`), or a run directory to replay")
    add_run_options(parser)
    parser.add_argument("--live", action="store_true", help="animate while simulating, paced to real time")
    parser.add_argument("--html", metavar="FILE", help="write the recorded animation as one standalone HTML file")
    parser.add_argument("--png", metavar="DIR", help="render frames with MuJoCo's Renderer (10 fps)")
    parser.add_argument("--no-wait", action="store_true", help="exit when done instead of serving until Ctrl-C")
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="the address the viewer listens on (default loopback; another one with a warning)",
    )
    parser.add_argument("--out", help="where the run's results go (default: a fresh runs/view/<scenario>/<time>/)")


def request(args: argparse.Namespace):
    """The options' text parsed into a :class:`~maglev.view.ViewRequest` (checked there)."""
    from maglev.view import ViewRequest

    return ViewRequest.of(
        scenario=args.scenario,
        settings=run_overrides(args),
        live=args.live,
        html=args.html,
        png=args.png,
        wait=not args.no_wait,
        out_dir=args.out,
        force=args.force,
        progress=shows_progress(args),
        host=args.host,
    )


def main(args: argparse.Namespace) -> int:
    if args.png is not None:  # before mujoco is first imported (the run settings import it): headless rendering
        import os

        os.environ.setdefault("MUJOCO_GL", "egl")
    from maglev.view import view_command

    return view_command(request(args))
