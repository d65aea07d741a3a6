"""The ``maglev`` command."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from controllers.base import DESIGN_GAP_M
from controllers.eimc import PAPER_K2_THETA_S, PAPER_THETA_S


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


def _positive(unit: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number ({unit})") from None
        if not (value > 0 and np.isfinite(value)):
            raise argparse.ArgumentTypeError(f"{value} {unit}: must be > 0")
        return value
    return parse


def _non_negative_ms(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (ms)") from None
    if not (value >= 0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{value} ms: a delay must be ≥ 0 ms")
    return value


def _discrete(block) -> dict:
    return {"num_z": block.num_z.tolist(), "den_z": block.den_z.tolist()}


def cmd_design(args: argparse.Namespace) -> int:
    from scenarios.build import ControllerSettings, build_controller, build_current_loop
    from twin import Plant

    rate = args.rate
    plant = Plant(control_period_s=1 / rate) if args.which != "current" else Plant()
    result: dict = {"controller": args.which, "rate_hz": rate, "dt_s": 1 / rate}
    if args.which == "current":
        loop = build_current_loop(plant, rate)
        d = loop.design
        result |= {"kp": d.kp_V_per_A, "ki": d.ki_V_per_A_s, "zeta": d.zeta, "omega_n_rad_s": d.omega_n_rad_s,
                   "units": {"kp": "V/A", "ki": "V/(A·s)"}}
        rows = [("Kp", d.kp_V_per_A, "V/A"), ("Ki", d.ki_V_per_A_s, "V/(A·s)"),
                ("ζ", d.zeta, ""), ("ωn", d.omega_n_rad_s, "rad/s")]
    else:
        settings = ControllerSettings(kind=args.which, rate_hz=rate, lambda_s=args.lambda_s,
                                      theta_s=args.theta_ms * 1e-3, k2_theta_s=args.k2_theta_ms * 1e-3)
        controller = build_controller(settings, plant)
        if args.which == "piv":
            d = controller.design
            result |= {"kp": d.kp_A_per_m, "ki": d.ki_A_per_m_s, "kv": d.kv_A_s_per_m, "kff": d.kff_A_per_m,
                       "gap_m": d.gap_m, "velocity_filter": {"omega": d.velocity_filter.omega_rad_s,
                                                             "zeta": d.velocity_filter.zeta},
                       "discrete": {"velocity_filter": _discrete(controller.velocity)},
                       "units": {"kp": "A/m", "ki": "A/(m·s)", "kv": "A·s/m", "kff": "A/m"}}
            rows = [("Kp", d.kp_A_per_m, "A/m"), ("Ki", d.ki_A_per_m_s, "A/(m·s)"),
                    ("Kv", d.kv_A_s_per_m, "A·s/m"), ("Kff", d.kff_A_per_m, "A/m")]
        else:
            d = controller.design
            result |= d.as_dict() | {"model_delay_samples": controller.delay_n,
                                     "discrete": {name: _discrete(getattr(controller, name))
                                                  for name in ("k0", "k1", "k2", "k3", "g_star")},
                                     "units": {"gain": "A/m (K3: A·s/m)", "tau": "s", "omega": "rad/s"}}
            rows = [("K0 gain (2/K)", d.k0_gain, "A/m"), ("K0 τ", d.tau1_s, "s"),
                    ("K1 gain (1/K)", d.k1_gain, "A/m"), ("K1 τ", d.tau1_s, "s"), ("K1 λ", d.lambda_s, "s"),
                    ("K2 Kc", d.k2_gain, "A/m"), ("K2 τc", d.k2_tau_s, "s"), ("K2 θ", d.k2_theta_s, "s"),
                    ("K3 Kp", d.k3_gain, "A·s/m"), ("K3 ω", d.k3_omega_rad_s, "rad/s"), ("K3 δ", d.k3_zeta, ""),
                    ("derivative filter τf", d.derivative_filter_s, "s"), ("model delay θ", d.theta_s, "s"),
                    ("model delay", controller.delay_n, "samples")]
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        print()
        return 0
    print(f"{args.which} design at {rate:g} Hz (continuous gains)")
    for name, value, unit in rows:
        print(f"  {name:<24}{value:>14.6g} {unit}")
    if "discrete" in result:
        print("discrete blocks (coefficients of z⁻¹):")
        for name, tf in result["discrete"].items():
            print(f"  {name:<8} num {np.array2string(np.array(tf['num_z']), precision=6)}")
            print(f"  {'':<8} den {np.array2string(np.array(tf['den_z']), precision=6)}")
    return 0


def _parse_set(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"--set {item!r}: must be key=value")
        out[key.strip()] = value
    return out


def load_config_file(path: str) -> dict:
    """Run settings from a TOML or JSON file: a table of RunConfig fields (or their CLI aliases)."""
    import tomllib

    file = Path(path)
    try:
        text = file.read_text()
    except OSError as error:
        raise UsageError(f"--config {path!r}: cannot read it ({error.strerror})") from None
    try:
        data = json.loads(text) if file.suffix.lower() == ".json" else tomllib.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as error:
        raise UsageError(f"--config {path!r}: not valid {'JSON' if file.suffix.lower() == '.json' else 'TOML'} ({error})") from None
    if not isinstance(data, dict):
        raise UsageError(f"--config {path!r}: must hold a table of settings, not {type(data).__name__}")
    nested = [key for key, value in data.items() if isinstance(value, (dict, list))]
    if nested:
        raise UsageError(f"--config {path!r}: {nested[0]!r} must be a single value, not a table or list")
    return dict(data)


def run_overrides(args: argparse.Namespace) -> dict:
    """The RunConfig overrides that ``maglev run``'s options ask for, in increasing priority:
    ``--config FILE``, the named options, ``--set`` (text values are parsed by the config,
    which names the field in any error)."""
    overrides: dict = load_config_file(args.config) if getattr(args, "config", None) else {}
    set_values = _parse_set(args.set or [])
    for option, field in (("controller", "controller"), ("lambda_s", "lambda_s"), ("delay_ms", "delay_ms"),
                          ("duration", "duration_s"), ("rate", "rate_hz"), ("seed", "seed")):
        value = getattr(args, option)
        if value is not None:
            overrides[field] = value
    if args.ideal_sensor:
        overrides["ideal_sensor"] = True
    if args.force:
        overrides["force"] = True
    return overrides | set_values


def _check_out_dir(path: Path, force: bool) -> None:
    if path.exists() and any(path.iterdir()) and not force:
        raise UsageError(f"--out {str(path)!r} exists and is not empty: choose another or pass --force")


def cmd_list(args: argparse.Namespace) -> int:
    from scenarios.build import CONTROLLERS
    from scenarios.registry import SCENARIOS

    print("scenarios:")
    for name, scenario in SCENARIOS.items():
        variants = ", ".join(v.label for v in scenario.variants) if len(scenario.variants) > 1 else ""
        print(f"  {name:<14}{scenario.title}" + (f"  [{variants}]" if variants else ""))
    print("controllers:")
    for name, text in CONTROLLERS.items():
        print(f"  {name:<14}{text}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from scenarios import registry
    from scenarios.scenario import run_scenario, validate

    scenario = registry.get(args.scenario)
    overrides = run_overrides(args)
    validate(scenario, overrides)  # every variant, before any output is written
    out = Path(args.out) if args.out else Path("runs") / scenario.name
    _check_out_dir(out, args.force)
    try:
        outcome = run_scenario(scenario, overrides, out_dir=out, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"maglev run: interrupted; the runs that finished are in {out}/", file=sys.stderr)
        return 130
    print(f"{scenario.title}")
    print(outcome.table())
    if outcome.combined:
        print("combined: " + json.dumps(outcome.combined, ensure_ascii=False))
    print(f"written to {out}/ (trace.csv, metrics.json, figure.png)")
    statuses = {r.outcome.status.value for _, r, _ in outcome.runs}
    return 1 if args.strict and statuses != {"ok"} else 0


def cmd_report(args: argparse.Namespace) -> int:
    from scenarios.report import build_report

    if (Path(args.out) / "results.md").exists() and not args.force:
        raise UsageError(f"--out {args.out!r} already holds a report: choose another or pass --force")
    try:
        path = build_report(Path(args.out), quick_mode=args.quick, progress=not args.quiet)
    except KeyboardInterrupt:
        print("maglev report: interrupted; nothing was written (the report is written at the end)", file=sys.stderr)
        return 130
    print(f"report written to {path}")
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    from scenarios.analysis import analyze, figures
    from scenarios.config import RunConfig
    from scenarios.io import save_figure_atomic, write_json_atomic

    overrides = {"controller": args.controller}
    for option, field in (("lambda_s", "lambda_s"), ("delay_ms", "delay_ms"), ("rate", "rate_hz")):
        if getattr(args, option) is not None:
            overrides[field] = getattr(args, option)
    overrides |= _parse_set(args.set or [])
    config = RunConfig().with_overrides(overrides)
    if args.retune and config.controller != "eimc":
        raise UsageError("--retune re-tunes the EIMC's K2 and λ: use it with --controller eimc")
    result = analyze(config, args.gap_mm)
    summary = result.summary() | {"config": config.as_dict()}
    if args.retune:
        from scenarios.analysis import most_stable_eimc

        summary["retuned"] = most_stable_eimc(config, args.gap_mm)
    if args.out:
        out = Path(args.out)
        bode, sens = figures(result)
        save_figure_atomic(bode, out / "bode.png", dpi=110)
        save_figure_atomic(sens, out / "sensitivity.png", dpi=110)
        write_json_atomic(out / "analysis.json", summary)
    if args.json:
        json.dump(summary, sys.stdout, indent=2, ensure_ascii=False)
        print()
        return 0
    a = result
    print(f"{a.controller.upper()} on the twin linearised at {a.gap_mm:g} mm, {config.rate_hz:g} Hz, "
          f"{config.delay_ms:g} ms added delay")
    print(f"  internally stable          {'yes' if a.internally_stable else 'NO'} "
          f"(spectral radius {a.spectral_radius:.5f}, {len(a.poles)} closed-loop poles)")
    print(f"  gain margin (reduction)    {a.gain_margin:.3f} ({20 * np.log10(a.gain_margin):.1f} dB) "
          f"at {a.phase_crossover_rad_s:.1f} rad/s")
    print(f"  phase margin               {a.phase_margin_deg:.1f}° at {a.gain_crossover_rad_s:.1f} rad/s")
    print(f"  delay margin               {a.delay_margin_ms:.2f} ms")
    print(f"  disk (stability) margin    {a.stability_margin:.3f}")
    print(f"  peak |S_yd|/K_b (eq. 15)   {a.s_yd_peak_db:.1f} dB ({a.s_yd_peak_m_per_A * 1e3:.2f} mm/A)  "
          f"{'within' if a.s_yd_peak_db <= 6 else 'ABOVE'} the 6 dB bound")
    print(f"  peak |R_ud| (eq. 16)       {a.r_ud_peak_db:.1f} dB ({a.r_ud_peak:.2f} A/A)  "
          f"{'within' if a.r_ud_peak_db <= 6 else 'ABOVE'} the 6 dB bound")
    print(f"  H∞ cost of eq. (17)        {a.hinf_cost:.3f} (W1 = 1/(2·K_b), W2 = 1/2; ≤ 1 meets both bounds)")
    slow = sorted(np.log(a.poles.astype(complex)) * config.rate_hz, key=lambda p: -p.real)[:6]
    print("  slowest closed-loop poles  " + ", ".join(f"{p.real:.1f}{p.imag:+.1f}j" for p in slow) + " rad/s")
    if args.retune:
        r = summary["retuned"]
        print(f"  re-tuned for stability     K_c = {r['kc_A_per_m']:.1f} A/m, τ_c = {r['tau_s'] * 1e3:.2f} ms, "
              f"λ = {r['lambda_s']:.3f} s: spectral radius {r['spectral_radius']:.5f} "
              f"({'stable' if r['stable'] else 'still unstable'}; from {r['start_spectral_radius']:.5f})")
    if args.out:
        print(f"written to {args.out}/ (analysis.json, bode.png, sensitivity.png)")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from scenarios import registry
    from scenarios.config import RunConfig
    from scenarios.io import save_figure_atomic
    from scenarios.scenario import validate
    from scenarios.sweep import (SweepInterrupted, grid_points, make_executor, map_figure, monte_carlo_points,
                                 parse_grid, parse_vary, run_sweep, write_rows)

    scenario = registry.get(args.scenario)
    base = run_overrides(args)
    validate(scenario, base)
    grid = parse_grid(args.grid or [])
    vary = parse_vary(args.vary or [])
    if args.monte_carlo and not vary:
        raise UsageError("--monte-carlo N needs at least one --vary key=±P%")
    if vary and not args.monte_carlo:
        raise UsageError("--vary needs --monte-carlo N")
    points = grid_points(grid)
    if args.monte_carlo:
        base_config = scenario.base.with_overrides(base)
        draws = monte_carlo_points(args.monte_carlo, vary, base_config, args.sweep_seed)
        points = [g | d for g in points for d in draws]
    for point in points:  # every point valid before anything runs
        RunConfig().with_overrides(base).with_overrides(point)
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{scenario.name}"
    _check_out_dir(out, args.force)
    executor, client = make_executor(args.workers, args.dask)
    swept = list(grid) + list(vary)
    try:
        with executor:
            rows = run_sweep(scenario.name, base, points, executor, args.sweep_seed, progress=not args.quiet,
                             on_rows=lambda r: write_rows(r, out))
    except SweepInterrupted as stop:
        write_rows(stop.rows, out)
        print(f"maglev sweep: interrupted; {len(stop.rows)} finished rows kept in {out}/", file=sys.stderr)
        return 130
    finally:
        if client is not None:
            client.close()
    write_rows(rows, out)
    save_figure_atomic(map_figure(rows, swept, f"{scenario.title}: sweep of {', '.join(swept) or 'nothing'}"),
                       out / "map.png", dpi=110)
    failed = sum(r.get("status") == "error" for r in rows)
    lost = sum(r.get("status") not in ("ok", "error") for r in rows)
    print(f"{len(points)} points, {len(rows)} runs: {len(rows) - failed - lost} ok, {lost} lost the ball, "
          f"{failed} failed; written to {out}/ (sweep.csv, sweep.parquet, map.png)")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    import os

    if args.png:
        os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless rendering
    from scenarios import registry
    from scenarios.runner import run, write_run
    from scenarios.scenario import validate
    from scenarios.view import MeshcatServer, MaglevScene, ViewerUnavailable, build_animation, export_html, loss_note, play_live, render_png
    from scenarios.io import write_text_atomic

    scenario = registry.get(args.scenario)
    overrides = run_overrides(args)
    validate(scenario, overrides)
    (variant, config), *rest = scenario.configs(overrides)
    if rest:
        print(f"maglev view: showing the first of {len(rest) + 1} variants ({variant.label}); "
              "choose another with --set", file=sys.stderr)
    out = Path(args.out) if args.out else Path("runs") / f"view-{scenario.name}"
    _check_out_dir(out, args.force)
    result = None
    try:
        with MeshcatServer() as server:
            print(f"meshcat: open {server.url}", flush=True)
            from twin.model import load_model

            scene = MaglevScene(server.vis, load_model(**config.plant_overrides()))
            if args.live:
                result = play_live(scene, config, progress=not args.quiet)
            else:
                result = run(config, progress=not args.quiet)
                server.vis.set_animation(build_animation(scene, result), play=True)
            write_run(result, out, scenario.metrics(result), {"scenario": scenario.name, "variant": variant.label})
            print(f"{scenario.title}: {result.outcome.status.value}{loss_note(result)}; results in {out}/")
            if args.html:
                if args.live:  # the live scene holds the last frame; the export is the recorded animation
                    server.vis.set_animation(build_animation(scene, result), play=True)
                write_text_atomic(Path(args.html), export_html(server.vis, result))
                print(f"standalone replay written to {args.html}")
            if args.png:
                count = render_png(result, Path(args.png))
                print(f"{count} frames rendered by MuJoCo into {args.png}/")
            if not args.no_wait:
                print("serving; press Ctrl-C to stop", flush=True)
                try:
                    while True:
                        time.sleep(0.5)
                except KeyboardInterrupt:
                    print("stopped", file=sys.stderr)
    except ViewerUnavailable as error:
        if result is None:  # the simulation still runs and its results are kept
            result = run(config, progress=not args.quiet)
            write_run(result, out, scenario.metrics(result), {"scenario": scenario.name, "variant": variant.label})
        print(f"maglev view: error: {error}; the simulation's results are in {out}/", file=sys.stderr)
        return 3
    return 0


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """The options of ``maglev run`` (also the base of ``maglev sweep``)."""
    parser.add_argument("--controller", choices=["eimc", "piv", "imc"], help="position controller")
    parser.add_argument("--lambda", dest="lambda_s", type=_positive("s"), help="IMC filter λ [s]")
    parser.add_argument("--delay-ms", dest="delay_ms", type=_non_negative_ms,
                        help="added transport delay on the current command [ms]")
    parser.add_argument("--duration", type=_positive("s"), help="simulated time [s]")
    parser.add_argument("--rate", type=_positive("Hz"), help="control rate [Hz] (1000/n)")
    parser.add_argument("--seed", type=int, help="sensor-noise seed")
    parser.add_argument("--ideal-sensor", action="store_true", help="no noise, no quantisation")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="any other setting (repeatable): a field of scenarios.config.RunConfig")
    parser.add_argument("--config", metavar="FILE", help="settings from a TOML or JSON file (fields of RunConfig)")
    parser.add_argument("--force", action="store_true",
                        help="overwrite a non-empty --out; allow runs longer than an hour")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="maglev", description="The Quanser MAGLEV digital twin.")
    sub = parser.add_subparsers(dest="command", required=True)

    lin = sub.add_parser("linearize", help="linearise the twin at a gap and compare with eq. (31)/(32)")
    lin.add_argument("--gap-mm", type=_positive_mm, default=DESIGN_GAP_M * 1e3, help="operating gap x_b0 [mm] (default 6, eq. 32)")
    lin.add_argument("--json", action="store_true", help="print JSON")
    lin.set_defaults(func=cmd_linearize)

    des = sub.add_parser("design", help="print a controller's designed gains, continuous and discrete")
    des.add_argument("which", choices=["eimc", "piv", "current"])
    des.add_argument("--lambda", dest="lambda_s", type=_positive("s"), default=0.2, help="EIMC λ [s] (default 0.2)")
    des.add_argument("--theta-ms", type=_non_negative_ms, default=PAPER_THETA_S * 1e3,
                     help="model delay θ [ms] (default 1, eq. 32)")
    des.add_argument("--k2-theta-ms", type=_positive("ms"), default=PAPER_K2_THETA_S * 1e3,
                     help="θ at which K2's rule, eqs. (24)-(25), is evaluated [ms] (default 10, eq. 35)")
    des.add_argument("--rate", type=_positive("Hz"), default=1000.0, help="control rate [Hz] (default 1000)")
    des.add_argument("--json", action="store_true", help="print JSON")
    des.set_defaults(func=cmd_design)

    lst = sub.add_parser("list", help="the scenarios and controllers")
    lst.set_defaults(func=cmd_list)

    run = sub.add_parser("run", help="run a scenario; writes trace.csv, metrics.json, figure.png")
    run.add_argument("scenario", help="scenario name (see `maglev list`)")
    add_run_options(run)
    run.add_argument("--out", help="output directory (default runs/<scenario>)")
    run.add_argument("--strict", action="store_true", help="exit 1 if any run lost the ball")
    run.set_defaults(func=cmd_run)

    ana = sub.add_parser("analyze", help="closed-loop poles, margins, sensitivities and eq. (17)'s H∞ cost")
    ana.add_argument("--controller", choices=["eimc", "piv"], default="eimc")
    ana.add_argument("--lambda", dest="lambda_s", type=_positive("s"), help="IMC filter λ [s]")
    ana.add_argument("--delay-ms", dest="delay_ms", type=_non_negative_ms, help="added delay [ms]")
    ana.add_argument("--gap-mm", type=_positive_mm, default=None, help="linearisation gap [mm] (default: the 9 mm set-point)")
    ana.add_argument("--rate", type=_positive("Hz"), help="control rate [Hz]")
    ana.add_argument("--set", action="append", metavar="KEY=VALUE", help="any run setting")
    ana.add_argument("--retune", action="store_true",
                     help="EIMC: search K2 and λ for the most stable loop (minimum spectral radius)")
    ana.add_argument("--json", action="store_true", help="print JSON")
    ana.add_argument("--out", help="write analysis.json, bode.png and sensitivity.png here")
    ana.set_defaults(func=cmd_analyze)

    swp = sub.add_parser("sweep", help="run a scenario over a grid or Monte-Carlo draws, in parallel")
    swp.add_argument("scenario", help="scenario name (see `maglev list`)")
    add_run_options(swp)
    swp.add_argument("--grid", action="append", metavar="KEY=V1,V2,...", help="a swept setting (repeatable)")
    swp.add_argument("--monte-carlo", type=int, metavar="N", help="N random draws of the --vary settings")
    swp.add_argument("--vary", action="append", metavar="KEY=±P%", help="a setting drawn uniformly within ±P %")
    swp.add_argument("--workers", type=int, help="local processes (default: the number of cores)")
    swp.add_argument("--dask", metavar="ADDRESS", help="run on this Dask distributed scheduler instead")
    swp.add_argument("--sweep-seed", type=int, default=0, help="seed the per-run seeds derive from")
    swp.add_argument("--out", help="output directory (default runs/sweep-<scenario>)")
    swp.set_defaults(func=cmd_sweep)

    view = sub.add_parser("view", help="watch a scenario in 3D (meshcat), live or replayed; export HTML")
    view.add_argument("scenario", help="scenario name (see `maglev list`)")
    add_run_options(view)
    view.add_argument("--live", action="store_true", help="animate while simulating, paced to real time")
    view.add_argument("--html", metavar="FILE", help="write the recorded animation as one standalone HTML file")
    view.add_argument("--png", metavar="DIR", help="also render frames with MuJoCo's Renderer (10 fps)")
    view.add_argument("--no-wait", action="store_true", help="exit when done instead of serving until Ctrl-C")
    view.add_argument("--out", help="where the run's results go (default runs/view-<scenario>)")
    view.set_defaults(func=cmd_view)

    rep = sub.add_parser("report", help="run every scenario; write the figures and results.md")
    rep.add_argument("--out", default="report", help="output directory (default ./report)")
    rep.add_argument("--quick", action="store_true", help="short runs (minutes → seconds)")
    rep.add_argument("--quiet", action="store_true", help="no progress bar")
    rep.add_argument("--force", action="store_true", help="overwrite an existing report in --out")
    rep.set_defaults(func=cmd_report)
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
