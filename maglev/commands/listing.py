"""``maglev list``: the scenarios (with their variants) and the controllers a run can name."""

from __future__ import annotations

import argparse

HELP = "the scenarios and controllers"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """No options."""


def main(args: argparse.Namespace) -> int:
    from maglev.scenarios.registry import SCENARIOS
    from maglev.sim.registry import names

    print("scenarios:")
    for name, scenario in SCENARIOS.items():
        variants = ", ".join(v.label for v in scenario.variants) if len(scenario.variants) > 1 else ""
        print(f"  {name:<14}{scenario.title}" + (f"  [{variants}]" if variants else ""))
    print("controllers (or any module:attr):")
    for name, text in names().items():
        print(f"  {name:<14}{text}")
    return 0
