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
from scenarios.figures import cps_figure, scenario_figure
from scenarios.io import save_figure_atomic, write_json_atomic, write_text_atomic
from scenarios.scenario import ScenarioResult, quick, run_scenario
from scenarios.servo import predicted_error_m
from scenarios.servo import tracking_windows as servo_windows

#: one ADC count of gap: K_B·20 V/4096 [mm], the smallest change the rig's sensor resolves
ADC_COUNT_MM = 2.83 * 20 / 4096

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


def _claims(results: dict[str, ScenarioResult]) -> list[dict]:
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
    by = {v.label: mm for v, _, mm in reg.runs}
    a, b = by.get("λ = 0.17 s"), by.get("λ = 0.2 s")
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
    by = {v.label: (r, mm) for v, r, mm in dl.runs}
    r30, m30 = by["30 ms added"]
    r10, m10 = by["10 ms added"]
    base = dl.runs[0][1].config.with_overrides({"delay_ms": 0.0})
    eimc_max = delay.max_stable_delay_ms(base)
    piv_max = delay.max_stable_delay_ms(base.with_overrides({"controller": "piv"}))
    within = m30["stable"] and m30["tracking_p2p_error_mm"] is not None and m30["tracking_p2p_error_mm"] <= 1.0
    claims.append({
        "section": "6.3",
        "claim": "With 30 ms added delay the oscillations stay within 1 mm",
        "twin": (f"10 ms: {_status(r10, m10)}; 30 ms: {_status(r30, m30)}. Linearised at "
                 f"{base.setpoint_mm:g} mm, the loop is stable up to {_ms(eimc_max)} added delay for the EIMC "
                 f"(model delay updated) and {_ms(piv_max)} for PIV"),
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
    claims = _claims(results)
    write_json_atomic(out_dir / "results.json", {"quick": quick_mode, "claims": claims,
                                                 "scenarios": {n: r.metrics_payload() for n, r in results.items()}})
    path = out_dir / "results.md"
    write_text_atomic(path, _markdown(results, claims, quick_mode))
    return path


def _markdown(results: dict[str, ScenarioResult], claims: list[dict], quick_mode: bool) -> str:
    from scenarios.cli import format_metrics_table

    lines = [
        "# The paper's claims against the twin",
        "",
        f"Generated by `maglev report{' --quick' if quick_mode else ''}` on "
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
    for name, result in results.items():
        scenario = result.scenario
        lines += ["", f"## {scenario.title}", "", f"![{name}](figures/{FIGURES[name]})", ""]
        if name == "compare":
            lines += ["![cps](figures/fig10_cps.png)", ""]
        lines += ["```", format_metrics_table(result), "```", "", scenario.description]
    return "\n".join(lines) + "\n"
