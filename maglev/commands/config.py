"""``maglev config``: the resolved run settings, the JSON Schema of a settings file, or a
controller's parameter schema."""

from __future__ import annotations

import argparse

from maglev.commands.options import add_run_options, print_json, run_overrides

HELP = "the run settings: resolved, or their JSON Schema"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_options(parser)
    parser.add_argument("--schema", action="store_true", help="the JSON Schema of a settings file")
    parser.add_argument("--params-of", metavar="CONTROLLER", help="the JSON Schema of a controller's parameters")


def main(args: argparse.Namespace) -> int:
    from maglev.sim.config import RunConfig, schema
    from maglev.sim.registry import resolve

    if args.params_of is not None:
        print_json(resolve(args.params_of).params.model_json_schema())
    elif args.schema:
        print_json(schema())
    else:
        print_json(RunConfig().with_overrides(run_overrides(args)).as_dict())
    return 0
