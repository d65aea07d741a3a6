"""``maglev calibrate``: fit the plant's constants to a recorded run (``maglev.calibrate``)."""

from __future__ import annotations

import argparse

from maglev.commands.options import parse_pairs, shows_progress

HELP = "fit the plant's constants to a recorded run (CSV or QUARC .mat)"

#: the fields (``maglev.calibrate.command.CalibrateRequest``'s, ``maglev.calibrate_recording``'s keywords)
#: whose option is not --field-name
OPTIONS = {"fixed": "--fix", "rate_hz": "--rate", "columns": "--column"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "recording", help="a CSV (time_s, gap_meas_mm or sensor_V, current_A, voltage_V, …) or .mat file"
    )
    parser.add_argument(
        "--fit",
        metavar="NAMES",
        help="what to fit, comma-separated (default: km, coil_resistance_ohm, "
        "inductance_H, sensor_gain_mm_per_V, sensor_offset_mm, delay_ms; add sensor_offset_drift_mm_per_s "
        "for a drifting sensor)",
    )
    parser.add_argument(
        "--fix",
        action="append",
        metavar="KEY=VALUE",
        help="hold a constant at a measured value, in its unit (mass_kg=0.0712)",
    )
    parser.add_argument(
        "--column",
        action="append",
        metavar="NAME=SOURCE[*SCALE]",
        help="our column NAME is the recording's column SOURCE (a .mat file: its row number), times SCALE "
        "to NAME's unit (current_A=I_mA*0.001, time_s=time_s*0.001 for milliseconds)",
    )
    parser.add_argument("--rate", metavar="HZ", help="the sample rate the recording must have [Hz]")
    parser.add_argument("--mat-variable", help="the .mat file's variable holding the matrix")
    parser.add_argument("--out", help="output directory (default: a fresh runs/calibrate/<time>/)")
    parser.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def request(args: argparse.Namespace):
    """The options' text parsed into a :class:`~maglev.calibrate.command.CalibrateRequest` (checked there):
    ``--fit a,b`` a list of names, ``--fix`` and ``--column`` their tables (a whole number as a
    .mat row)."""
    from maglev.calibrate.command import CalibrateRequest

    fit = None if args.fit is None else [name.strip() for name in args.fit.split(",") if name.strip()]
    columns = {key: int(v) if v.strip().isdigit() else v for key, v in parse_pairs(args.column, "--column").items()}
    return CalibrateRequest.of(
        recording=args.recording,
        out_dir=args.out,
        force=args.force,
        fit=fit,
        fixed=parse_pairs(args.fix, "--fix"),
        columns=columns,
        rate_hz=args.rate,
        mat_variable=args.mat_variable,
        progress=shows_progress(args),
    )


def main(args: argparse.Namespace) -> int:
    from maglev.api import execute_calibrate

    calibration, out = execute_calibrate(request(args))
    print(calibration.summary_text())
    print(
        f"written to {out}/ ({', '.join(sorted(path.name for path in out.iterdir()))}); "
        f"run on it: maglev run SCENARIO --config {out}/calibrated.toml"
    )
    return 0
