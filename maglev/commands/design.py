"""``maglev design``: a controller's designed gains, continuous and discrete (``maglev.api.design``)."""

from __future__ import annotations

import argparse

from maglev.commands.options import parse_pairs, print_json

HELP = "print a controller's designed gains, continuous and discrete"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("which", help="eimc, piv, lqr, current (the current loop), or a controller with describe()")
    parser.add_argument("--lambda", dest="lambda_s", help="EIMC λ [s] (default 0.2)")
    parser.add_argument("--theta-ms", dest="theta_ms", help="model delay θ [ms] (default 1, eq. 32)")
    parser.add_argument(
        "--k2-theta-ms",
        dest="k2_theta_ms",
        help="θ at which K2's rule, eqs. (24)-(25), is evaluated [ms] (default 10, eq. 35)",
    )
    parser.add_argument("--rate", default="1000", help="control rate [Hz] (default 1000)")
    parser.add_argument("--set", action="append", metavar="controller.KEY=VALUE", help="a controller parameter")
    parser.add_argument("--json", action="store_true", help="print JSON")


#: the fields whose option is not ``--`` and the field's name with ``-`` (``maglev.request``)
OPTIONS = {"rate_hz": "--rate", "params": "--set"}


def request(args: argparse.Namespace):
    """The options' text parsed into a :class:`~maglev.request.DesignRequest` (checked there)."""
    from maglev.request import DesignRequest

    params = {key: getattr(args, key) for key in ("lambda_s", "theta_ms", "k2_theta_ms") if getattr(args, key)}
    params |= {key.removeprefix("controller."): value for key, value in parse_pairs(args.set).items()}
    return DesignRequest.of(which=args.which, rate_hz=args.rate, params=params)


def main(args: argparse.Namespace) -> int:
    from maglev.api import execute_design

    result = execute_design(request(args))
    if args.json:
        print_json(result.as_dict())
        return 0
    blocks = " (continuous gains; their discrete blocks below)" if "discrete" in result.gains else ""
    print(f"{args.which} design at {result.rate_hz:g} Hz{blocks}")
    for name, value, unit in result.rows:
        print(f"  {name:<24}{value:>14.6g} {unit}")
    if "discrete" in result.gains:
        print("discrete blocks (coefficients of z⁻¹):")
        for name, tf in result.gains["discrete"].items():
            print(f"  {name:<8} num {[round(c, 8) for c in tf['num_z']]}")
            print(f"  {'':<8} den {[round(c, 8) for c in tf['den_z']]}")
    return 0
