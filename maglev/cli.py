"""The ``maglev`` command: parse, call, print.

Options are passed through as text to the one check each setting has (``sim.config``); a
user's mistake is a ConfigError, printed as one line with exit code 2; anything else is a
bug and keeps its traceback (exit code 1).  Heavy modules are imported inside the commands,
so ``maglev --help`` and ``maglev list`` start fast.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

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


def _print_json(payload) -> None:
    json.dump(payload, sys.stdout, indent=2, ensure_ascii=False)
    print()


def _parse_set(items: list[str] | None) -> dict[str, str]:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: must be key=value")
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
    return overrides | _parse_set(args.set)


# ---- commands ----------------------------------------------------------------------------------
def cmd_linearize(args) -> int:
    from maglev.sim.fields import GapMM, checked

    gap_mm = checked(GapMM, args.gap_mm, "--gap-mm")
    if args.chain:
        from maglev.sim.build import design_plant, format_chain

        chain = design_plant(_rate_hz(args.rate)).describe_chain(gap_mm * 1e-3)
        if args.json:
            _print_json(chain)
        else:
            print(format_chain(chain))
        return 0
    from maglev.twin import Plant
    from maglev.twin.linearize import comparison, format_comparison

    result = comparison(Plant(), gap_mm * 1e-3)
    if args.json:
        _print_json(result)
    else:
        print(format_comparison(result))
    return 0


def _rate_hz(text: str) -> float:
    """``--rate`` checked as the run configuration checks it (a ConfigError naming it)."""
    from maglev.sim.config import RunConfig

    return RunConfig().with_overrides({"rate": text}).rate_hz


def cmd_design(args) -> int:
    from maglev.sim.build import build_controller, design_plant
    from maglev.sim.config import RunConfig

    plant = design_plant(_rate_hz(args.rate))
    if args.which == "current":
        gains, rows = plant.current_loop().design.describe()
    else:
        overrides = {"controller": args.which} | {
            f"controller.{key}": getattr(args, key)
            for key in ("lambda_s", "theta_ms", "k2_theta_ms")
            if getattr(args, key) is not None
        }
        config = RunConfig(rate_hz=plant.rate_hz).with_overrides(overrides | _parse_set(args.set))
        controller = build_controller(config, plant)
        if not hasattr(controller, "describe"):
            raise ConfigError(f"controller {args.which!r}: it describes no design")
        gains, rows = controller.describe()
    result = {"controller": args.which, "rate_hz": plant.rate_hz, "dt_s": plant.dt} | gains
    if args.json:
        _print_json(result)
        return 0
    print(f"{args.which} design at {plant.rate_hz:g} Hz (continuous gains)")
    for name, value, unit in rows:
        print(f"  {name:<24}{value:>14.6g} {unit}")
    if "discrete" in result:
        print("discrete blocks (coefficients of z⁻¹):")
        for name, tf in result["discrete"].items():
            print(f"  {name:<8} num {[round(c, 8) for c in tf['num_z']]}")
            print(f"  {'':<8} den {[round(c, 8) for c in tf['den_z']]}")
    return 0


def cmd_list(args) -> int:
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


def cmd_config(args) -> int:
    from maglev.sim.config import RunConfig, schema
    from maglev.sim.registry import resolve

    if args.params_of:
        _print_json(resolve(args.params_of).params.model_json_schema())
    elif args.schema:
        _print_json(schema())
    else:
        config = RunConfig().with_overrides(run_overrides(args))
        _print_json(config.as_dict())
    return 0


def cmd_run(args) -> int:
    from maglev.api import run_scenario_to

    against = [name.strip() for name in (args.against or "").split(",") if name.strip()]
    outcome, out = run_scenario_to(
        args.scenario, run_overrides(args), args.out, force=args.force, progress=not args.quiet, against=against
    )
    print(outcome.scenario.title)
    print(outcome.table())
    if outcome.combined:
        print("combined: " + json.dumps(outcome.combined, ensure_ascii=False))
    print(f"written to {out}/ (trace.csv, metrics.json, figure.png)")
    statuses = {r.outcome.status.value for _, r, _ in outcome.runs}
    return 1 if args.strict and statuses != {"ok"} else 0


def cmd_report(args) -> int:
    from maglev.report import build_report

    if (Path(args.out) / "results.md").exists() and not args.force:
        raise ConfigError(f"--out {args.out!r} already holds a report: choose another or pass --force")
    path = build_report(
        Path(args.out), quick_mode=args.quick, progress=not args.quiet, controllers=args.controller or ()
    )
    print(f"report written to {path}")
    return 0


def cmd_analyze(args) -> int:
    from maglev.api import analyze_to

    summary, text, out = analyze_to(
        run_overrides(args), args.gap_mm, retune=args.retune, out=args.out, force=args.force
    )
    if args.json:
        _print_json(summary)
    else:
        print(text)
        print(f"written to {out}/ (analysis.json, bode.png, sensitivity.png)")
    return 0


def cmd_sweep(args) -> int:
    from maglev.sweep import sweep_command

    return sweep_command(
        args.scenario,
        run_overrides(args),
        grid=args.grid or [],
        vary=args.vary or [],
        monte_carlo=args.monte_carlo,
        workers=args.workers,
        dask=args.dask,
        sweep_seed=args.sweep_seed,
        out=args.out,
        force=args.force,
        progress=not args.quiet,
        resume=args.resume,
    )


def cmd_calibrate(args) -> int:
    from maglev.calibrate import calibrate_command
    from maglev.outputs import fresh_out_dir, mark_latest

    columns = {key: int(value) if value.isdigit() else value for key, value in _parse_set(args.column).items()}
    fixed = _parse_set(args.fix)
    out = fresh_out_dir("calibrate", args.out, args.force)
    calibration = calibrate_command(
        args.recording,
        out,
        fit=args.fit,
        column_map=columns or None,
        rate_hz=args.rate,
        progress=not args.quiet,
        fixed=fixed or None,
        mat_variable=args.mat_variable,
    )
    mark_latest(out)
    print(calibration.summary_text())
    print(
        f"written to {out}/ (results.md, calibration.json, calibrated.toml, figures); "
        f"run on it: maglev run SCENARIO --config {out}/calibrated.toml"
    )
    return 0


def cmd_view(args) -> int:
    if args.png:
        import os

        os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is first imported: headless rendering
    from maglev.view import view_command

    return view_command(
        args.scenario,
        run_overrides(args),
        live=args.live,
        html=args.html,
        png=args.png,
        wait=not args.no_wait,
        out=args.out,
        force=args.force,
        progress=not args.quiet,
        host=args.host,
    )


def cmd_serve(args) -> int:
    from maglev.sil.server import serve_command

    return serve_command(
        args.scenario,
        run_overrides(args),
        host=args.host,
        port=args.port,
        pace=args.pace,
        deadline_ms=args.deadline_ms,
        timeout_s=args.timeout,
        allow_remote=args.allow_remote,
        out=args.out,
        force=args.force,
        strict=args.strict,
    )


def cmd_client(args) -> int:
    from maglev.sil.client import client_command

    return client_command(
        run_overrides(args), scenario=args.scenario, host=args.host, port=args.port, timeout_s=args.timeout
    )


# ---- the parser ------------------------------------------------------------------------------
def add_run_options(parser: argparse.ArgumentParser) -> None:
    """The options that choose a run's settings (``run``, ``sweep``, ``view``, ``analyze``)."""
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="maglev", description="The Quanser MAGLEV digital twin.")
    sub = parser.add_subparsers(dest="command", required=True)

    lin = sub.add_parser("linearize", help="linearise the twin at a gap and compare with eq. (31)/(32)")
    lin.add_argument("--gap-mm", default="6", help="operating gap x_b0 [mm] (default 6, eq. 32)")
    lin.add_argument(
        "--chain",
        action="store_true",
        help="the current-command → gap model a controller drives (current loop and ZOH included)",
    )
    lin.add_argument("--discrete", action="store_true", help="with --chain: at the control rate (it always is)")
    lin.add_argument("--rate", default="1000", help="with --chain: the control rate [Hz] (default 1000)")
    lin.add_argument("--json", action="store_true", help="print JSON")
    lin.set_defaults(func=cmd_linearize)

    des = sub.add_parser("design", help="print a controller's designed gains, continuous and discrete")
    des.add_argument("which", help="eimc, piv, current (the current loop), or a controller with describe()")
    des.add_argument("--lambda", dest="lambda_s", help="EIMC λ [s] (default 0.2)")
    des.add_argument("--theta-ms", dest="theta_ms", help="model delay θ [ms] (default 1, eq. 32)")
    des.add_argument(
        "--k2-theta-ms",
        dest="k2_theta_ms",
        help="θ at which K2's rule, eqs. (24)-(25), is evaluated [ms] (default 10, eq. 35)",
    )
    des.add_argument("--rate", default="1000", help="control rate [Hz] (default 1000)")
    des.add_argument("--set", action="append", metavar="controller.KEY=VALUE", help="a controller parameter")
    des.add_argument("--json", action="store_true", help="print JSON")
    des.set_defaults(func=cmd_design)

    lst = sub.add_parser("list", help="the scenarios and controllers")
    lst.set_defaults(func=cmd_list)

    cfg = sub.add_parser("config", help="the run settings: resolved, or their JSON Schema")
    add_run_options(cfg)
    cfg.add_argument("--schema", action="store_true", help="the JSON Schema of a settings file")
    cfg.add_argument("--params-of", metavar="CONTROLLER", help="the JSON Schema of a controller's parameters")
    cfg.set_defaults(func=cmd_config)

    run = sub.add_parser("run", help="run a scenario; writes trace.csv, metrics.json, figure.png")
    run.add_argument("scenario", help="scenario name (see `maglev list`)")
    add_run_options(run)
    run.add_argument("--out", help="output directory (default: a fresh runs/<scenario>/<time>/)")
    run.add_argument("--strict", action="store_true", help="exit 1 if any run lost the ball")
    run.add_argument("--against", metavar="NAMES", help="also run these controllers (comma-separated), side by side")
    run.set_defaults(func=cmd_run)

    ana = sub.add_parser("analyze", help="closed-loop poles, margins, sensitivities and eq. (17)'s H∞ cost")
    add_run_options(ana)
    ana.add_argument("--gap-mm", default=None, help="linearisation gap [mm] (default: the 9 mm set-point)")
    ana.add_argument(
        "--retune", action="store_true", help="EIMC: search K2 and λ for the most stable loop (minimum spectral radius)"
    )
    ana.add_argument("--json", action="store_true", help="print JSON")
    ana.add_argument(
        "--out", help="where analysis.json, bode.png, sensitivity.png go (default: a fresh runs/analyze/<time>/)"
    )
    ana.set_defaults(func=cmd_analyze)

    swp = sub.add_parser("sweep", help="run a scenario over a grid or Monte-Carlo draws, in parallel")
    swp.add_argument("scenario", help="scenario name (see `maglev list`)")
    add_run_options(swp)
    swp.add_argument("--grid", action="append", metavar="KEY=V1,V2,...", help="a swept setting (repeatable)")
    swp.add_argument("--monte-carlo", type=int, metavar="N", help="N random draws of the --vary settings")
    swp.add_argument("--vary", action="append", metavar="KEY=±P%%", help="a setting drawn uniformly within ±P %%")
    swp.add_argument("--workers", type=int, help="local processes (default: the number of cores)")
    swp.add_argument("--dask", metavar="ADDRESS", help="run on this Dask distributed scheduler instead")
    swp.add_argument("--sweep-seed", type=int, default=0, help="seed the per-run seeds derive from")
    swp.add_argument("--out", help="output directory (default: a fresh runs/sweep-<scenario>/<time>/)")
    swp.add_argument(
        "--resume",
        metavar="DIR",
        help="go on with the sweep in DIR (the same command): run only the points it lacks or that failed",
    )
    swp.set_defaults(func=cmd_sweep)

    view = sub.add_parser("view", help="watch a scenario in 3D (meshcat), live or replayed; export HTML")
    view.add_argument("scenario", help="scenario name (see `maglev list`), or a run directory to replay")
    add_run_options(view)
    view.add_argument("--live", action="store_true", help="animate while simulating, paced to real time")
    view.add_argument("--html", metavar="FILE", help="write the recorded animation as one standalone HTML file")
    view.add_argument("--png", metavar="DIR", help="render frames with MuJoCo's Renderer (10 fps)")
    view.add_argument("--no-wait", action="store_true", help="exit when done instead of serving until Ctrl-C")
    view.add_argument(
        "--host",
        default="127.0.0.1",
        help="the address the viewer listens on (default loopback; another one with a warning)",
    )
    view.add_argument("--out", help="where the run's results go (default: a fresh runs/view-<scenario>/<time>/)")
    view.set_defaults(func=cmd_view)

    cal = sub.add_parser("calibrate", help="fit the plant's constants to a recorded run (CSV or QUARC .mat)")
    cal.add_argument("recording", help="a CSV (time_s, gap_meas_mm or sensor_V, current_A, voltage_V, …) or .mat file")
    cal.add_argument(
        "--fit",
        metavar="NAMES",
        help="what to fit, comma-separated (default: km, coil_resistance_ohm, "
        "inductance_H, sensor_gain_mm_per_V, sensor_offset_mm, delay_ms; add sensor_offset_drift_mm_per_s "
        "for a drifting sensor)",
    )
    cal.add_argument(
        "--fix",
        action="append",
        metavar="KEY=VALUE",
        help="hold a constant at a measured value, in its unit (mass_kg=0.0712)",
    )
    cal.add_argument(
        "--column",
        action="append",
        metavar="NAME=SOURCE[*SCALE]",
        help="our column NAME is the recording's column SOURCE (a .mat file: its row number), times SCALE "
        "to NAME's unit (current_A=I_mA*0.001, time_s=time_s*0.001 for milliseconds)",
    )
    cal.add_argument("--rate", metavar="HZ", help="the sample rate the recording must have [Hz]")
    cal.add_argument("--mat-variable", help="the .mat file's variable holding the matrix")
    cal.add_argument("--out", help="output directory (default: a fresh runs/calibrate/<time>/)")
    cal.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    cal.add_argument("--quiet", action="store_true", help="no progress bar")
    cal.set_defaults(func=cmd_calibrate)

    from maglev.sil.options import DEFAULT_HOST, DEFAULT_PORT, PACES  # docs/sil.md

    srv = sub.add_parser("serve", help="the twin in real time, for a controller in another process (UDP)")
    srv.add_argument("scenario", help="scenario name (see `maglev list`)")
    add_run_options(srv)
    srv.add_argument(
        "--host", default=DEFAULT_HOST, metavar="ADDRESS", help=f"address to listen on (default {DEFAULT_HOST})"
    )
    srv.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        metavar="P",
        help=f"UDP port (default {DEFAULT_PORT}; 0: any free one)",
    )
    srv.add_argument("--allow-remote", action="store_true", help="allow a --host other than loopback")
    srv.add_argument(
        "--pace",
        choices=PACES,
        default="realtime",
        help="realtime, or none: lock-step, as fast as the controller answers",
    )
    srv.add_argument(
        "--deadline-ms",
        type=float,
        metavar="MS",
        help="real time: a reply's budget after its tick is sent [ms] (default 90 %% of the period)",
    )
    srv.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="wait this long for a controller, and for a valid reply before it counts as lost [s]",
    )
    srv.add_argument("--out", help="output directory (default: a fresh runs/serve-<scenario>/<time>/)")
    srv.add_argument("--strict", action="store_true", help="exit 1 if the run's status is not ok")
    srv.set_defaults(func=cmd_serve)

    cln = sub.add_parser("client", help="run a controller as the remote side of `maglev serve`")
    add_run_options(cln)
    cln.add_argument("--scenario", metavar="NAME", help="build the controller as this scenario's first variant does")
    cln.add_argument(
        "--host", default=DEFAULT_HOST, metavar="ADDRESS", help=f"the twin's address (default {DEFAULT_HOST})"
    )
    cln.add_argument(
        "--port", type=int, default=DEFAULT_PORT, metavar="P", help=f"the twin's UDP port (default {DEFAULT_PORT})"
    )
    cln.add_argument(
        "--timeout", type=float, default=10.0, metavar="S", help="give up after this long without the twin [s]"
    )
    cln.set_defaults(func=cmd_client)

    rep = sub.add_parser("report", help="run every scenario; write the figures and results.md")
    rep.add_argument("--out", default="report", help="output directory (default ./report)")
    rep.add_argument("--quick", action="store_true", help="short runs (minutes → seconds)")
    rep.add_argument("--quiet", action="store_true", help="no progress bar")
    rep.add_argument("--force", action="store_true", help="overwrite an existing report in --out")
    rep.add_argument(
        "--controller",
        action="append",
        metavar="NAME",
        help="add this controller (a name or module:attr) to every comparison (repeatable)",
    )
    rep.set_defaults(func=cmd_report)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as error:
        print(f"maglev {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as stop:
        print(f"maglev {args.command}: interrupted; {stop or 'nothing was written'}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
