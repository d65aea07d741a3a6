"""The ``maglev`` command."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


class UsageError(Exception):
    """Bad input from the user: printed without a traceback, exit code 2."""


def _positive_mm(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (mm)") from None
    if not (0 < value <= 14):
        raise argparse.ArgumentTypeError(f"{value} mm is outside (0, 14] mm, the ball's travel")
    return value


def _relative_error(value: float, reference: float) -> float:
    return abs(value - reference) / abs(reference)


def cmd_linearize(args: argparse.Namespace) -> int:
    from twin import Plant
    from twin.linearize import analytic, linearize

    plant = Plant()
    gap_m = args.gap_mm * 1e-3
    lin = linearize(plant, gap_m)
    ref = analytic(plant, gap_m)
    result = {
        "gap_mm": args.gap_mm,
        "equilibrium_current_A": lin.equilibrium_current_A,
        "ball_poles_rad_s": list(lin.ball_poles_rad_s),
        "coil_pole_rad_s": lin.coil_pole_rad_s,
        "gain_m_per_A": lin.gain_m_per_A,
        "time_constant_s": 1 / lin.ball_poles_rad_s[1],
        "current_to_gap_tf": {"num": lin.current_to_gap_num.tolist(),
                              "den": lin.current_to_gap_den.tolist()},
        "A": lin.A.tolist(),
        "B": lin.B.tolist(),
        "state": ["gap_m", "velocity_m_s", "current_A"],
        "input": "voltage_V",
        "analytic": ref,
    }
    result["relative_error"] = {
        "equilibrium_current_A": _relative_error(lin.equilibrium_current_A, ref["equilibrium_current_A"]),
        "ball_pole_rad_s": _relative_error(lin.ball_poles_rad_s[1], ref["ball_poles_rad_s"][1]),
        "coil_pole_rad_s": _relative_error(lin.coil_pole_rad_s, ref["coil_pole_rad_s"]),
        "gain_m_per_A": _relative_error(lin.gain_m_per_A, ref["gain_m_per_A"]),
    }
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        print()
        return 0
    np.set_printoptions(precision=6, suppress=False)
    err = result["relative_error"]
    print(f"Twin linearised at x_b0 = {args.gap_mm:g} mm (mjd_transitionFD, continuous time)")
    print("state (Δx_b [m], Δẋ_b [m/s], ΔI [A]), input ΔV [V]")
    print(f"A =\n{lin.A}\nB =\n{lin.B}")
    print(f"{'quantity':<28}{'twin':>16}{'eq. (31)/(32)':>16}{'rel. error':>12}")
    rows = [
        ("equilibrium current [A]", lin.equilibrium_current_A, ref["equilibrium_current_A"], err["equilibrium_current_A"]),
        ("ball poles ±ω_b [rad/s]", lin.ball_poles_rad_s[1], ref["ball_poles_rad_s"][1], err["ball_pole_rad_s"]),
        ("coil pole [rad/s]", lin.coil_pole_rad_s, ref["coil_pole_rad_s"], err["coil_pole_rad_s"]),
        ("gain K_b [m/A]", lin.gain_m_per_A, ref["gain_m_per_A"], err["gain_m_per_A"]),
        ("time constant τ [s]", result["time_constant_s"], ref["time_constant_s"], err["ball_pole_rad_s"]),
    ]
    for name, twin_value, formula, rel in rows:
        print(f"{name:<28}{twin_value:>16.6g}{formula:>16.6g}{rel:>12.2e}")
    num, den = lin.current_to_gap_num, lin.current_to_gap_den
    print(f"Δx_b/ΔI (twin)     = ({np.array2string(num, precision=5)}) / ({np.array2string(den, precision=5)})")
    omega = ref["ball_poles_rad_s"][1]
    print(f"Δx_b/ΔI (eq. 31)   = −{ref['gain_m_per_A'] * omega**2:.5g} / (s² − {omega**2:.5g})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="maglev", description="The Quanser MAGLEV digital twin.")
    sub = parser.add_subparsers(dest="command", required=True)

    lin = sub.add_parser("linearize", help="linearise the twin at a gap and compare with eq. (31)/(32)")
    lin.add_argument("--gap-mm", type=_positive_mm, default=6.0, help="operating gap x_b0 [mm] (default 6)")
    lin.add_argument("--json", action="store_true", help="print JSON")
    lin.set_defaults(func=cmd_linearize)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (UsageError, ValueError) as exc:
        print(f"maglev {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
