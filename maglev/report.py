"""``maglev report``: every scenario, the paper's figures, and its claims against the twin.

Writes into OUT: ``results.md`` (the claims table, each metric with its unit, and how each
number was obtained), ``results.json`` (every metric of every run) and ``figures/``
(Figs. 6–10 equivalents and the IMC run).
"""

from __future__ import annotations

import datetime
import math
from pathlib import Path

import numpy as np

from scenarios import compare, delay, registry
from sim.analysis import most_stable_eimc
from maglev.figures import cps_figure, scenario_figure
from maglev.outputs import save_figure_atomic, write_json_atomic, write_text_atomic
from scenarios.scenario import ScenarioResult, quick, run_scenario
from scenarios.servo import predicted_error_m
from twin.sensor import SensorParams
from scenarios.servo import tracking_windows as servo_windows

#: one ADC count of gap: K_B·20 V/4096 [mm], the smallest change the rig's sensor resolves
ADC_COUNT_MM = SensorParams().sensitivity_m_per_V * SensorParams().lsb_V * 1e3

FIGURES = {
    "servo": "fig6_servo.png",
    "regulatory": "fig7_regulatory.png",
    "delay": "fig8_delay.png",
    "compare": "fig9_compare.png",
    "imc-unstable": "fig_imc_unstable.png",
}


def _lambda_reason(a: dict, b: dict) -> str:
    """Why the two λ's compare as they do (a: λ = 0.17, b: λ = 0.2), from the measured numbers."""
    parts = []
    if a["iae_mm_s"] is not None and b["iae_mm_s"] is not None:
        slower = "λ = 0.2" if b["iae_mm_s"] > a["iae_mm_s"] else "λ = 0.17"
        parts.append(f"{slower} has the larger IAE. S_yd = (1 − P·K1)·G/(1 + G·K2) (eq. 15): a larger λ makes "
                     "P·K1 slower, so (1 − P·K1) stays large over a wider band and the disturbance is removed "
                     "more slowly.")
    if a["peak_deviation_mm"] is not None and b["peak_deviation_mm"] is not None:
        if b["peak_deviation_mm"] < a["peak_deviation_mm"]:
            parts.append("λ = 0.2 has the smaller peak: K1's high-frequency gain τ₁/(λ·|K|) is larger for the "
                         "smaller λ, so λ = 0.17 reacts harder to the sudden 0.2 mm and overshoots more.")
        else:
            parts.append("λ = 0.17 also has the smaller peak.")
    parts.append("The disturbance enters as 0.2 mm added to the measured gap (the paper's wording); "
                 "`--set disturbance=force` runs the physical variant.")
    return " ".join(parts)


def _verdict(ok: int, total: int) -> str:
    return "reproduced" if ok == total else "partly" if ok else "not reproduced"


def _claims(results: dict[str, ScenarioResult], search_iterations: int = 200) -> list[dict]:
    claims = []

    servo = results["servo"].runs[0]
    m = servo[2]
    transient, p2p = m["max_transient_error_mm"], m["tracking_p2p_error_mm"]
    _, tracking = servo_windows(servo[1])
    predicted = float(np.ptp(predicted_error_m(servo[1])[tracking]) * 1e3)
    ok = sum(x is not None and x <= claim + ADC_COUNT_MM for x, claim in ((transient, 0.014), (p2p, 0.004)))
    claims.append({
        "section": "6.1",
        "claim": "EIMC servo: max error 0.014 mm in the initial transient, 0.004 mm peak-to-peak while tracking",
        "twin": f"max transient error {_mm(transient)}, tracking peak-to-peak {_mm(p2p)} (EIMC, λ = 0.2 s)",
        "verdict": _verdict(ok, 2),
        "reason": (f"With a perfect model eq. (14) makes the EIMC's servo response P*·K1, a first-order lag of "
                   f"λ = 0.2 s, and eq. (37) moves at up to 1.2 Hz. The linearised loop (the implemented "
                   f"controller on the twin's linearisation at 9 mm) predicts {predicted:.3f} mm peak-to-peak "
                   f"for this very reference; the nonlinear twin gives {_mm(p2p)}. The paper's 0.004 mm is a third "
                   f"of one ADC count ({ADC_COUNT_MM:.4f} mm), below what the rig's sensor can resolve."),
    })

    reg = results["regulatory"]
    by = {v.slug: mm for v, _, mm in reg.runs}
    a, b = by.get("lambda-0.17"), by.get("lambda-0.2")
    wins = sum(b[k] is not None and a[k] is not None and b[k] < a[k] for k in ("peak_deviation_mm", "iae_mm_s"))
    claims.append({
        "section": "6.2",
        "claim": "λ = 0.2 rejects the 0.2 mm disturbance better than λ = 0.17",
        "twin": (f"peak deviation {_mm(a['peak_deviation_mm'])} (λ = 0.17) vs {_mm(b['peak_deviation_mm'])} (λ = 0.2); "
                 f"IAE {a['iae_mm_s']:.4f} vs {b['iae_mm_s']:.4f} mm·s; recovery {_s(a['recovery_time_s'])} vs "
                 f"{_s(b['recovery_time_s'])}"),
        "verdict": _verdict(wins, 2),
        "reason": _lambda_reason(a, b),
    })

    dl = results["delay"]
    by = {v.slug: (r, mm) for v, r, mm in dl.runs}
    r30, m30 = by["delay-30ms"]
    r10, m10 = by["delay-10ms"]
    base = dl.runs[0][1].config.with_overrides({"delay_ms": 0.0})
    searches = {d: most_stable_eimc(base.with_overrides({"delay_ms": d}), max_iterations=search_iterations)
                for d in (20.0, 30.0)}
    eimc_max = delay.max_stable_delay_ms(base)
    piv_max = delay.max_stable_delay_ms(base.with_overrides({"controller": "piv"}))
    within = m30["stable"] and m30["tracking_p2p_error_mm"] is not None and m30["tracking_p2p_error_mm"] <= 1.0
    claims.append({
        "section": "6.3",
        "claim": "With 30 ms added delay the oscillations stay within 1 mm",
        "twin": (f"10 ms: {_status(r10, m10)}; 30 ms: {_status(r30, m30)}. Linearised at "
                 f"{base.setpoint_mm:g} mm, the loop is stable up to {_ms(eimc_max)} added delay for the EIMC "
                 f"(model delay updated) and {_ms(piv_max)} for PIV. Re-tuning K2 and λ to minimise the spectral "
                 f"radius reaches {searches[20.0]['spectral_radius']:.4f} at 20 ms "
                 f"({'stable' if searches[20.0]['stable'] else 'unstable'}) but no lower than "
                 f"{searches[30.0]['spectral_radius']:.4f} at 30 ms "
                 f"({'stable' if searches[30.0]['stable'] else 'unstable'})"),
        "verdict": "reproduced" if within else "not reproduced",
        "reason": ("A 30 ms delay is 1.7 times the unstable pole's time constant τ₁ = 17.5 ms: outside eq. (24)'s "
                   "domain θ/τ₁ ≤ 1.5, so the paper's own K2 rule cannot be applied, and K2 keeps its eq. (35) "
                   f"tuning. {_delay_reason(m30)} The delay sits on the current command, the input of the "
                   "G = G*·e^(−θs) that the EIMC models."),
    })

    cmp_ = results["compare"]
    cps = cmp_.combined.get("cps_at_1Hz_mm2", {})
    lower = cmp_.combined.get("lower_low_frequency_cps")
    claims.append({
        "section": "6.4",
        "claim": "EIMC has a lower low-frequency CPSD of the tracking error than PIV",
        "twin": (f"CPS at 1 Hz: EIMC {cps.get('eimc', math.nan):.4g} mm², PIV {cps.get('piv', math.nan):.4g} mm²"
                 if cps else "a run was lost; no spectrum"),
        "verdict": "reproduced" if lower == "eimc" else "not reproduced",
        "reason": ("Below 1 Hz the EIMC's tracking is P*·K1 with a 0.2 s lag, while Quanser's PIV places its "
                   "poles at 19 rad/s and 30 rad/s with a feed-forward that holds the set-point statically, so PIV "
                   "follows the 0.5 Hz components of eq. (37) with the smaller error." if lower == "piv" else
                   "The EIMC's error has less power below 1 Hz than PIV's."),
    })

    imc = results["imc-unstable"].runs[0]
    im = imc[2]
    lost = imc[1].outcome.status.value != "ok"
    claims.append({
        "section": "3",
        "claim": "Conventional IMC goes unbounded on the unstable plant",
        "twin": (f"{_status(imc[1], im)} after a 0.01 mm disturbance; the gap deviation grew at "
                 f"{im['gap_growth_rate_1_s'] or math.nan:.1f} 1/s (ω_b = {im['ball_pole_rad_s']:.1f} rad/s); "
                 f"the command changed by at most {im['max_command_change_A'] * 1e3:.2f} mA"),
        "verdict": "partly" if lost else "not reproduced",
        "reason": ("IMC cannot hold the ball: with a perfect model its loop is the open loop Q·G (eq. 6), and the "
                   "ball's unstable mode grows at ≈ ω_b until the ball is lost. What grows without bound is the "
                   "ball's deviation, not the control signal, which barely moves before the loss."),
    })
    return claims


def _delay_reason(metrics: dict) -> str:
    if metrics["linear_stable"]:
        return (f"The linearised interconnection is stable (spectral radius {metrics['spectral_radius']:.4f}), so "
                "what the twin shows is the nonlinear loop's behaviour.")
    return (f"The linearised interconnection has an eigenvalue outside the unit circle (spectral radius "
            f"{metrics['spectral_radius']:.4f}): the loop is unstable, not merely oscillating.")


def _mm(x):
    return "—" if x is None else f"{x:.4f} mm"


def _s(x):
    return "not recovered" if x is None else f"{x:.3f} s"


def _ms(x):
    return "no" if x is None else f"{x:g} ms"


def _status(result, metrics):
    status = result.outcome.status.value
    if status == "ok":
        return f"stable, tracking peak-to-peak {_mm(metrics.get('tracking_p2p_error_mm'))}"
    return f"{status} at {result.outcome.t_end_s:.3f} s"


ANALYSED = (("EIMC, λ = 0.17 s", {"controller": "eimc", "controller.lambda_s": 0.17}),
            ("EIMC, λ = 0.2 s", {"controller": "eimc", "controller.lambda_s": 0.2}),
            ("PIV", {"controller": "piv"}))


def _analysis_section(quick_mode: bool, figures: Path) -> tuple[list[dict], dict, dict]:
    """The analysis table, the H∞ comparison of K2 and the regulatory peak for each K2."""
    from maglev.figures import analysis_figures
    from sim.analysis import analyze, optimise_k2
    from sim.config import RunConfig

    rows = []
    for label, overrides in ANALYSED:
        a = analyze(RunConfig().with_overrides(overrides))
        rows.append({"label": label} | a.summary())
        if label == "EIMC, λ = 0.2 s":
            bode, sens = analysis_figures(a)
            save_figure_atomic(bode, figures / "analysis_bode_eimc.png", dpi=110)
            save_figure_atomic(sens, figures / "analysis_sensitivity_eimc.png", dpi=110)
    k2 = optimise_k2(RunConfig())
    regulatory = registry.get("regulatory")
    if quick_mode:
        regulatory = quick(regulatory)
    comparison = {}
    for name, values in (("rule", k2["rule"]), ("optimum", k2["optimum"])):
        overrides = {"controller.lambda_s": 0.2, "controller.k2_kc_A_per_m": values["kc_A_per_m"],
                     "controller.k2_tau_s": values["tau_s"]}
        a = analyze(RunConfig().with_overrides(overrides))
        (_, run_result, metrics), = run_scenario(regulatory, overrides, progress=False).runs
        comparison[name] = values | {"phase_margin_deg": a.phase_margin_deg, "delay_margin_ms": a.delay_margin_ms,
                                     "gain_margin": a.gain_margin, "internally_stable": a.internally_stable,
                                     "regulatory_peak_deviation_mm": metrics["peak_deviation_mm"],
                                     "regulatory_iae_mm_s": metrics["iae_mm_s"],
                                     "regulatory_status": run_result.outcome.status.value}
    return rows, comparison, k2


def _sweep_map(quick_mode: bool, figures: Path) -> dict:
    """The delay × λ stability map, EIMC and PIV side by side, on local processes."""
    from maglev.figures import map_figure
    from maglev.sweep import grid_points, make_executor, run_sweep, sweep_points

    delays = [0.0, 4.0, 8.0, 12.0] if quick_mode else [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0]
    grid = {"controller": ["eimc", "piv"], "delay_ms": delays, "controller.lambda_s": [0.1, 0.2, 0.3]}
    base = {"duration_s": 4.0 if quick_mode else 10.0}
    points = sweep_points(registry.get("delay"), base, grid_points(grid))
    executor, _ = make_executor()
    with executor:
        rows = run_sweep("delay", base, points, executor, progress=False)
    save_figure_atomic(map_figure(rows, ["delay_ms", "controller.lambda_s", "controller"],
                                  "Servo tracking with added delay: RMS error, and where the ball is lost"),
                       figures / "map_delay_lambda.png", dpi=110)
    tolerated = {}
    for controller in ("eimc", "piv"):
        ok = [r["delay_ms"] for r in rows if r.get("controller") == controller and r.get("status") == "ok"]
        tolerated[controller] = max(ok) if ok else None
    return {"grid": grid, "base": base, "rows": rows, "largest_delay_kept_ms": tolerated}


MISMATCH = {"mass_kg": 0.10, "km": 0.10, "coil_resistance_ohm": 0.20, "inductance_H": 0.20}


def _mismatch_sweep(quick_mode: bool) -> dict:
    """Monte-Carlo plant mismatch (controllers designed on the nominal model), EIMC and PIV."""
    from maglev.sweep import grid_points, make_executor, monte_carlo_points, run_sweep

    draws = monte_carlo_points(6 if quick_mode else 24, MISMATCH, registry.get("servo").base, seed=0)
    points = [g | d for g in grid_points({"controller": ["eimc", "piv"]}) for d in draws]
    executor, _ = make_executor()
    with executor:
        rows = run_sweep("servo", {"duration_s": 6.0 if quick_mode else 15.0}, points, executor, progress=False)
    for row in rows:
        row["liftable"] = _liftable(row)
    summary = {}
    for controller in ("eimc", "piv"):
        mine = [r for r in rows if r.get("controller") == controller]
        rms = [r["tracking_rms_error_mm"] for r in mine if r.get("status") == "ok" and r.get("tracking_rms_error_mm")]
        summary[controller] = {"runs": len(mine), "kept": sum(r.get("status") == "ok" for r in mine),
                               "liftable": sum(r["liftable"] for r in mine),
                               "kept_unliftable": sum(r.get("status") == "ok" and not r["liftable"] for r in mine),
                               "median_rms_mm": float(np.median(rms)) if rms else None,
                               "worst_rms_mm": float(np.max(rms)) if rms else None}
    return {"spread": MISMATCH, "summary": summary, "rows": rows}


def _liftable(row: dict) -> bool:
    """Whether the 24 V rail can lift this plant's ball off the post at all:
    I_c0(T_b) = T_b·√(2·M·g/K_m) ≤ V_max/(R_c + R_s)."""
    from sim.fields import nominal_params
    from twin.params import PlantParams

    nominal = nominal_params()
    drawn = {k: row[k] for k in MISMATCH}
    params = PlantParams(**(nominal.__dict__ | drawn))
    return params.equilibrium_current_A(params.travel_m) <= params.voltage_limit_V / params.resistance_ohm


def build_report(out_dir: Path, quick_mode: bool = False, progress: bool = True) -> Path:
    """Run everything, write figures, results.json and results.md into ``out_dir``."""
    out_dir = Path(out_dir)
    figures = out_dir / "figures"
    results: dict[str, ScenarioResult] = {}
    for name, scenario in registry.SCENARIOS.items():
        results[name] = run_scenario(quick(scenario) if quick_mode else scenario, progress=progress)
        fig = scenario_figure(scenario.title, [(v, r) for v, r, _ in results[name].runs])
        save_figure_atomic(fig, figures / FIGURES[name], dpi=110)
    spectra = {}
    for variant, result, _ in results["compare"].runs:
        if result.outcome.status.value == "ok":
            f, cps, _ = compare.error_spectrum(result)
            spectra[variant.label] = (f, cps)
    if spectra:
        save_figure_atomic(cps_figure("Cumulative power spectrum of the tracking error (paper Fig. 10)", spectra),
                           figures / "fig10_cps.png", dpi=110)
    analysis_rows, k2_comparison, k2 = _analysis_section(quick_mode, figures)
    sweep = _sweep_map(quick_mode, figures)
    sweep["mismatch"] = _mismatch_sweep(quick_mode)
    claims = _claims(results, search_iterations=60 if quick_mode else 200) + [_k2_claim(k2_comparison)]
    write_json_atomic(out_dir / "results.json", {
        "quick": quick_mode, "claims": claims, "analysis": analysis_rows, "k2": k2_comparison | {"search": k2},
        "sweep": {k: v for k, v in sweep.items() if k != "rows"} | {"rows": sweep["rows"]},
        "scenarios": {n: r.metrics_payload() for n, r in results.items()}})
    path = out_dir / "results.md"
    write_text_atomic(path, _markdown(results, claims, quick_mode, analysis_rows, k2_comparison, sweep))
    return path


def _k2_claim(comparison: dict) -> dict:
    rule, best = comparison["rule"], comparison["optimum"]
    solves = rule["hinf_cost"] <= best["hinf_cost"] * 1.01
    return {
        "section": "4.1",
        "claim": "K2's tuning rule, eqs. (24)–(25), solves the H∞ problem of eq. (17)",
        "twin": (f"eq. (17)'s cost is {rule['hinf_cost']:.3f} with the rule's K2 (K_c = {rule['kc_A_per_m']:.1f} A/m, "
                 f"τ_c = {rule['tau_s'] * 1e3:.2f} ms) and {best['hinf_cost']:.3f} at the numerical optimum "
                 f"(K_c = {best['kc_A_per_m']:.1f} A/m, τ_c = {best['tau_s'] * 1e3:.2f} ms)"),
        "verdict": "reproduced" if solves else "not reproduced",
        "reason": (("Minimising J = sup‖(W1·S_yd, W2·R_ud)‖ over (K_c, τ_c) on the implemented loop, subject to "
                    "internal stability, finds a lower cost than the rule's: the rule is a tuning heuristic, not the "
                    "solution of eq. (17) with the paper's 6 dB weights." if not solves else
                    "The rule's K2 is at the optimum of eq. (17) with these weights.")
                   + f" The optimum is not better everywhere: its delay margin is {best['delay_margin_ms']:.1f} ms "
                   f"against the rule's {rule['delay_margin_ms']:.1f} ms, and the regulatory test's sensor step "
                   f"moves the ball by {_mm(best['regulatory_peak_deviation_mm'])} against "
                   f"{_mm(rule['regulatory_peak_deviation_mm'])}: eq. (17) weighs a disturbance at the plant input, "
                   "and a higher-gain K2 reacts harder to a step in the measurement."),
    }


def _markdown(results: dict[str, ScenarioResult], claims: list[dict], quick_mode: bool, analysis_rows: list[dict],
              k2: dict, sweep: dict) -> str:
    lines = [
        "# The paper's claims against the twin",
        "",
        f"Generated by `maglev report{' --quick' if quick_mode else ''} --out DIR` on "
        f"{datetime.date.today().isoformat()}; every number below comes from that one command.",
        "Default settings: EIMC designed on the twin's own linearisation at 6 mm (eq. 32), λ = 0.2 s, model delay "
        "θ = 1 ms, K2 from eqs. (24)–(25) at θ = 10 ms (eq. 35), 1 kHz control, sensor noise σ = 0.005 mm, "
        "12-bit ADC; the ball starts on the post and the reference slews at 5 mm/s.",
        "",
        "| § | claim | twin | verdict | why |",
        "|---|---|---|---|---|",
    ]
    for c in claims:
        lines.append(f"| {c['section']} | {c['claim']} | {c['twin']} | **{c['verdict']}** | {c['reason']} |")
    lines += ["", "## Linear analysis at the 9 mm set-point", "",
              "The implemented discrete controllers on the twin's linearisation (`maglev analyze`; "
              "see `scenarios/analysis.py` for the definitions and the weights W1 = 1/(2·K_b), W2 = 1/2).", "",
              "| controller | stable | spectral radius | gain margin (reduction) | phase margin | delay margin "
              "| peak \\|S_yd\\|/K_b | peak \\|R_ud\\| | H∞ cost (eq. 17) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for row in analysis_rows:
        lines.append(f"| {row['label']} | {'yes' if row['internally_stable'] else 'no'} | {row['spectral_radius']:.4f} | "
                     f"{row['gain_margin']:.3f} | {row['phase_margin_deg']:.1f}° | {row['delay_margin_ms']:.2f} ms | "
                     f"{row['s_yd_peak_db']:.1f} dB | {row['r_ud_peak_db']:.1f} dB | {row['hinf_cost']:.3f} |")
    lines += ["", "![bode](figures/analysis_bode_eimc.png)", "", "![sensitivity](figures/analysis_sensitivity_eimc.png)",
              "", "## K2: the rule of eqs. (24)–(25) against the numerical H∞ optimum of eq. (17)", "",
              "| K2 | K_c [A/m] | τ_c [ms] | H∞ cost | phase margin | delay margin | regulatory peak deviation "
              "| regulatory IAE |", "|---|---|---|---|---|---|---|---|"]
    for name in ("rule", "optimum"):
        r = k2[name]
        lines.append(f"| {name} | {r['kc_A_per_m']:.1f} | {r['tau_s'] * 1e3:.2f} | {r['hinf_cost']:.3f} | "
                     f"{r['phase_margin_deg']:.1f}° | {r['delay_margin_ms']:.2f} ms | "
                     f"{_mm(r['regulatory_peak_deviation_mm'])} | {r['regulatory_iae_mm_s']:.4f} mm·s |")
    kept = sweep["largest_delay_kept_ms"]
    lines += ["", "## Stability map: added delay × λ, EIMC and PIV", "",
              f"`maglev sweep delay --grid controller=eimc,piv --grid delay_ms=… --grid lambda=0.1,0.2,0.3 "
              f"--duration {sweep['base']['duration_s']:g}`. The largest added delay at which the ball was kept: "
              f"EIMC {_ms(kept['eimc'])}, PIV {_ms(kept['piv'])}.", "", "![map](figures/map_delay_lambda.png)"]
    mismatch = sweep["mismatch"]
    spread = ", ".join(f"{k} ±{v:.0%}" for k, v in mismatch["spread"].items())
    lines += ["", "## Model mismatch: Monte-Carlo plants, controllers designed on the nominal one", "",
              f"`maglev sweep servo --grid controller=eimc,piv --monte-carlo N --vary …` with {spread} "
              "(uniform draws).  Some draws cannot be lifted off the post by any controller: lift-off needs "
              "I_c0(14 mm) = 14 mm·√(2·M·g/K_m) ≤ 24 V/(R_c + R_s), which a heavier ball, a weaker magnet or a "
              "warmer coil breaks; those are counted apart.", "",
              "| controller | runs | liftable by the rail | ball kept | kept though not liftable | "
              "median tracking RMS error | worst |", "|---|---|---|---|---|---|---|"]
    for controller, s in mismatch["summary"].items():
        lines.append(f"| {controller.upper()} | {s['runs']} | {s['liftable']} | {s['kept']} | {s['kept_unliftable']} | "
                     f"{_mm(s['median_rms_mm'])} | {_mm(s['worst_rms_mm'])} |")
    for name, result in results.items():
        scenario = result.scenario
        lines += ["", f"## {scenario.title}", "", f"![{name}](figures/{FIGURES[name]})", ""]
        if name == "compare":
            lines += ["![cps](figures/fig10_cps.png)", ""]
        lines += ["```", result.table(), "```", "", scenario.description]
    return "\n".join(lines) + "\n"
