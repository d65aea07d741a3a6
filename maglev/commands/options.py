"""What several commands share: the run options, their overrides, JSON on stdout.

An option's text is checked where the run configuration checks it (``sim.config`` for run
settings) or by the command's typed request (``maglev.request``), so a bad value is a
ConfigError naming the option, the value and what is allowed.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from maglev.sim.errors import ConfigError

#: the CLI options that set a run setting directly: option dest → setting
RUN_OPTIONS = {
    "controller": "controller",
    "lambda_s": "lambda",
    "delay_ms": "delay_ms",
    "duration": "duration_s",
    "rate": "rate_hz",
    "seed": "seed",
}


def shows_progress(args: argparse.Namespace) -> bool:
    """A progress bar for a command on a terminal, unless ``--quiet``: never into a pipe or a
    log file, where each redraw would be a line of carriage returns."""
    return not args.quiet and sys.stderr.isatty()


def print_json(payload: Any) -> None:
    json.dump(payload, sys.stdout, indent=2, ensure_ascii=False)
    print()


def parse_pairs(items: list[str] | None, option: str = "--set") -> dict[str, str]:
    """``KEY=VALUE`` items (repeatable option) as {KEY: VALUE text}."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{option} {item!r}: must be key=value")
        out[key.strip()] = value
    return out


def run_overrides(args: argparse.Namespace) -> dict:
    """The settings the options ask for, in increasing priority: ``--config FILE``, the named
    options, ``--set`` (all as given: the run configuration parses and checks them)."""
    from maglev.sim.config import load_settings_file

    overrides: dict = load_settings_file(args.config) if getattr(args, "config", None) else {}
    for option, setting in RUN_OPTIONS.items():
        value = getattr(args, option, None)
        if value is not None:
            overrides[setting] = value
    if getattr(args, "ideal_sensor", False):
        overrides["ideal_sensor"] = True
    if getattr(args, "force", False):
        overrides["force"] = True
    return overrides | parse_pairs(getattr(args, "set", None))


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """The options that choose a run's settings (``run``, ``sweep``, ``view``, ``analyze`` …)."""
    parser.add_argument("--controller", help="position controller: a name (maglev list) or module:attr")
    parser.add_argument("--lambda", dest="lambda_s", metavar="L", help="the IMC filter's λ [s] (EIMC, IMC)")
    parser.add_argument(
        "--delay-ms", dest="delay_ms", metavar="D", help="added transport delay on the current command [ms]"
    )
    parser.add_argument("--duration", metavar="S", help="simulated time [s]")
    parser.add_argument("--rate", metavar="HZ", help="control rate [Hz] (1000/n)")
    parser.add_argument("--seed", metavar="N", help="sensor-noise seed")
    parser.add_argument("--ideal-sensor", action="store_true", help="no noise, no quantisation")
    parser.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any setting (repeatable): see `maglev config --schema`; controller.KEY for the "
        "controller's own parameters",
    )
    parser.add_argument("--config", metavar="FILE", help="settings from a TOML or JSON file")
    parser.add_argument(
        "--force", action="store_true", help="overwrite a non-empty --out; allow runs longer than an hour"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
