"""The ``maglev`` command: the parser built from ``maglev.commands``, and the dispatch.

Each command's module declares its options and calls the library (``maglev.commands``).
Here only the outcome becomes an exit code: a user's mistake (a ConfigError) is one line on
stderr naming the option, the value and what is allowed, exit 2 (``--debug`` adds its
traceback); Ctrl-C is 130; a closed stdout (``maglev config … | head``) ends quietly;
anything else is a bug of ours and keeps its traceback, exit 1.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
from types import ModuleType

from maglev.commands import COMMANDS
from maglev.sim.errors import ConfigError

#: the exit status of a command whose reader went away: 128 + SIGPIPE, as a shell reports it
BROKEN_PIPE = 141


def command_module(name: str) -> ModuleType:
    return importlib.import_module(f"maglev.commands.{COMMANDS[name]}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="maglev", description="The Quanser MAGLEV digital twin.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        module = command_module(name)
        command = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.add_argument(
            "--debug", action="store_true", help="show the traceback behind an error in your input, too"
        )
        command.set_defaults(main=module.main)
    return parser


def one_line(error: BaseException | str) -> str:
    return " ".join(str(error).split())


def shown(error: ConfigError, command: str) -> str:
    """The error as the command line says it: a request's field named by its option
    (``maglev.request``: the command module's ``OPTIONS``, else ``--field-name``)."""
    from maglev.request import FieldError, option_namer

    if isinstance(error, FieldError):
        return error.shown(option_namer(getattr(command_module(command), "OPTIONS", None)))
    return str(error)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = args.main(args)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler, not at exit
        return code
    except ConfigError as error:
        if args.debug:
            traceback.print_exc()
        print(f"maglev {args.command}: error: {one_line(shown(error, args.command))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as stop:
        print(f"maglev {args.command}: interrupted; {one_line(stop) or 'nothing was written'}", file=sys.stderr)
        return 130
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)  # Python's own advice: no second error at exit
        os.dup2(devnull, sys.stdout.fileno())
        return BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
