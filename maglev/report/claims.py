"""The paper's claims against the twin's numbers, and the verdicts on controllers beyond it.

Each claim is a dict: section, claim, the twin's numbers (text with units), a verdict
(``reproduced``, ``partly``, ``not reproduced``) decided from the numbers, and the reason.
Runs are found by their variant's slug (``lambda-0.2``, ``delay-30ms``, ``piv``), never by
their display label.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from maglev.twin.sensor import SensorParams

if TYPE_CHECKING:
    from maglev.report.measure import ReportData

#: one ADC count of gap: K_B·20 V/4096 [mm], the smallest change the rig's sensor resolves
ADC_COUNT_MM = SensorParams().count_m * 1e3


def by_slug(result) -> dict:
    """A scenario's runs by variant slug: slug → (RunResult, metrics)."""
    return {variant.slug: (run_result, metrics) for variant, run_result, metrics in result.runs}


def verdict(ok: int, total: int) -> str:
    return "reproduced" if ok == total else "partly" if ok else "not reproduced"


def mm(x):
    return "—" if x is None else f"{x:.4f} mm"


def seconds(x):
    return "not recovered" if x is None else f"{x:.3f} s"


def ms(x):
    return "no" if x is None else f"{x:g} ms"


def status_text(result, metrics) -> str:
    status = result.outcome.status.value
    if status == "ok":
        return f"stable, tracking peak-to-peak {mm(metrics.get('tracking_p2p_error_mm'))}"
    return f"{status} at {result.outcome.t_end_s:.3f} s"


def servo_claim(results, predicted_mm: float) -> dict:
    ((run_result, m),) = by_slug(results["servo"]).values()
    transient, p2p = m["max_transient_error_mm"], m["tracking_p2p_error_mm"]
    ok = sum(x is not None and x <= claim + ADC_COUNT_MM for x, claim in ((transient, 0.014), (p2p, 0.004)))
    return {
        "section": "6.1",
        "claim": "EIMC servo: max error 0.014 mm in the initial transient, 0.004 mm peak-to-peak while tracking",
        "twin": f"max transient error {mm(transient)}, tracking peak-to-peak {mm(p2p)} (EIMC, λ = 0.2 s)",
        "verdict": verdict(ok, 2),
        "reason": (
            f"With a perfect model eq. (14) makes the EIMC's servo response P*·K1, a first-order lag of "
            f"λ = 0.2 s, and eq. (37) moves at up to 1.2 Hz. The linearised loop (the implemented "
            f"controller on the twin's linearisation at 9 mm) predicts {predicted_mm:.3f} mm peak-to-peak "
            f"for this very reference; the nonlinear twin gives {mm(p2p)}. The paper's 0.004 mm is a third "
            f"of one ADC count ({ADC_COUNT_MM:.4f} mm), below what the rig's sensor can resolve."
        ),
    }


def _lambda_reason(a: dict, b: dict) -> str:
    """Why the two λ's compare as they do (a: λ = 0.17, b: λ = 0.2), from the measured numbers."""
    parts = []
    if a["iae_mm_s"] is not None and b["iae_mm_s"] is not None and a["iae_mm_s"] != b["iae_mm_s"]:
        slower = "λ = 0.2" if b["iae_mm_s"] > a["iae_mm_s"] else "λ = 0.17"
        parts.append(
            f"{slower} has the larger IAE. S_yd = (1 − P·K1)·G/(1 + G·K2) (eq. 15): a larger λ makes "
            "P·K1 slower, so (1 − P·K1) stays large over a wider band and the disturbance is removed "
            "more slowly."
        )
    if a["peak_deviation_mm"] is not None and b["peak_deviation_mm"] is not None:
        if b["peak_deviation_mm"] < a["peak_deviation_mm"]:
            parts.append(
                "λ = 0.2 has the smaller peak: K1's high-frequency gain τ₁/(λ·|K|) is larger for the "
                "smaller λ, so λ = 0.17 reacts harder to the sudden 0.2 mm and overshoots more."
            )
        elif b["peak_deviation_mm"] > a["peak_deviation_mm"]:
            parts.append("λ = 0.17 also has the smaller peak.")
        else:
            parts.append("The two peaks are equal.")
    parts.append(
        "The disturbance enters as 0.2 mm added to the measured gap (the paper's wording); "
        "`--set disturbance=force` runs the physical variant."
    )
    return " ".join(parts)


def regulatory_claim(results) -> dict:
    runs = by_slug(results["regulatory"])
    a, b = runs["lambda-0.17"][1], runs["lambda-0.2"][1]
    wins = sum(b[k] is not None and a[k] is not None and b[k] < a[k] for k in ("peak_deviation_mm", "iae_mm_s"))
    return {
        "section": "6.2",
        "claim": "λ = 0.2 rejects the 0.2 mm disturbance better than λ = 0.17",
        "twin": (
            f"peak deviation {mm(a['peak_deviation_mm'])} (λ = 0.17) vs {mm(b['peak_deviation_mm'])} (λ = 0.2); "
            f"IAE {a['iae_mm_s']:.4f} vs {b['iae_mm_s']:.4f} mm·s; recovery {seconds(a['recovery_time_s'])} vs "
            f"{seconds(b['recovery_time_s'])}"
        ),
        "verdict": verdict(wins, 2),
        "reason": _lambda_reason(a, b),
    }


def _delay_reason(metrics: dict) -> str:
    if metrics["linear_stable"]:
        return (
            f"The linearised interconnection is stable (spectral radius {metrics['spectral_radius']:.4f}), so "
            "what the twin shows is the nonlinear loop's behaviour."
        )
    return (
        f"The linearised interconnection has an eigenvalue outside the unit circle (spectral radius "
        f"{metrics['spectral_radius']:.4f}): the loop is unstable, not merely oscillating."
    )


def delay_claim(results, limits: dict) -> dict:
    runs = by_slug(results["delay"])
    (r10, m10), (r30, m30) = runs["delay-10ms"], runs["delay-30ms"]
    largest, searches = limits["largest_stable_delay_ms"], limits["retuned"]
    within = m30["stable"] and m30["tracking_p2p_error_mm"] is not None and m30["tracking_p2p_error_mm"] <= 1.0

    def searched(d):
        return f"{searches[d]['spectral_radius']:.4f} at {d} ms ({'stable' if searches[d]['stable'] else 'unstable'})"

    return {
        "section": "6.3",
        "claim": "With 30 ms added delay the oscillations stay within 1 mm",
        "twin": (
            f"10 ms: {status_text(r10, m10)}; 30 ms: {status_text(r30, m30)}. Linearised at "
            f"{limits['setpoint_mm']:g} mm, the loop is stable up to {ms(largest['eimc'])} added delay for the "
            f"EIMC (model delay updated) and {ms(largest['piv'])} for PIV. Re-tuning K2 and λ to minimise the "
            f"spectral radius reaches {searched('20')} but no lower than {searched('30')}"
        ),
        "verdict": "reproduced" if within else "not reproduced",
        "reason": (
            "A 30 ms delay is 1.7 times the unstable pole's time constant τ₁ = 17.5 ms: outside eq. (24)'s "
            "domain θ/τ₁ ≤ 1.5, so the paper's own K2 rule cannot be applied, and K2 keeps its eq. (35) "
            f"tuning. {_delay_reason(m30)} The delay sits on the current command, the input of the "
            "G = G*·e^(−θs) that the EIMC models."
        ),
    }


def spectrum_claim(results) -> dict:
    runs = by_slug(results["compare"])
    cps = {slug: runs[slug][1].get("cps_at_1Hz_mm2") for slug in ("eimc", "piv") if slug in runs}
    have = len(cps) == 2 and None not in cps.values()
    lower = min(cps, key=cps.__getitem__) if have else None
    return {
        "section": "6.4",
        "claim": "EIMC has a lower low-frequency CPSD of the tracking error than PIV",
        "twin": (
            f"CPS at 1 Hz: EIMC {cps['eimc']:.4g} mm², PIV {cps['piv']:.4g} mm²"
            if have
            else "a run was lost; no spectrum"
        ),
        "verdict": "reproduced" if lower == "eimc" else "not reproduced",
        "reason": (
            "Below 1 Hz the EIMC's tracking is P*·K1 with a 0.2 s lag, while Quanser's PIV places its "
            "poles at 19 rad/s and 30 rad/s with a feed-forward that holds the set-point statically, so PIV "
            "follows the 0.5 Hz components of eq. (37) with the smaller error."
            if lower == "piv"
            else "The EIMC's error has less power below 1 Hz than PIV's."
        ),
    }


def imc_claim(results) -> dict:
    ((run_result, m),) = by_slug(results["imc-unstable"]).values()
    lost = run_result.outcome.status.value != "ok"
    return {
        "section": "3",
        "claim": "Conventional IMC goes unbounded on the unstable plant",
        "twin": (
            f"{status_text(run_result, m)} after a 0.01 mm disturbance; the gap deviation grew at "
            f"{m['gap_growth_rate_1_s'] or math.nan:.1f} 1/s (ω_b = {m['ball_pole_rad_s']:.1f} rad/s); "
            f"the command changed by at most {m['max_command_change_A'] * 1e3:.2f} mA"
        ),
        "verdict": "partly" if lost else "not reproduced",
        "reason": (
            "IMC cannot hold the ball: with a perfect model its loop is the open loop Q·G (eq. 6), and the "
            "ball's unstable mode grows at ≈ ω_b until the ball is lost. What grows without bound is the "
            "ball's deviation, not the control signal, which barely moves before the loss."
        ),
    }


def k2_claim(comparison: dict) -> dict:
    rule, best = comparison["rule"], comparison["optimum"]
    solves = rule["hinf_cost"] <= best["hinf_cost"] * 1.01
    return {
        "section": "4.1",
        "claim": "K2's tuning rule, eqs. (24)–(25), solves the H∞ problem of eq. (17)",
        "twin": (
            f"eq. (17)'s cost is {rule['hinf_cost']:.3f} with the rule's K2 (K_c = {rule['kc_A_per_m']:.1f} A/m, "
            f"τ_c = {rule['tau_s'] * 1e3:.2f} ms) and {best['hinf_cost']:.3f} at the numerical optimum "
            f"(K_c = {best['kc_A_per_m']:.1f} A/m, τ_c = {best['tau_s'] * 1e3:.2f} ms)"
        ),
        "verdict": "reproduced" if solves else "not reproduced",
        "reason": (
            (
                "Minimising J = sup‖(W1·S_yd, W2·R_ud)‖ over (K_c, τ_c) on the implemented loop, subject to "
                "internal stability, finds a lower cost than the rule's: the rule is a tuning heuristic, not the "
                "solution of eq. (17) with the paper's 6 dB weights."
                if not solves
                else "The rule's K2 is at the optimum of eq. (17) with these weights."
            )
            + f" The optimum is not better everywhere: its delay margin is {best['delay_margin_ms']:.1f} ms "
            f"against the rule's {rule['delay_margin_ms']:.1f} ms, and the regulatory test's sensor step "
            f"moves the ball by {mm(best['regulatory_peak_deviation_mm'])} against "
            f"{mm(rule['regulatory_peak_deviation_mm'])}: eq. (17) weighs a disturbance at the plant input, "
            "and a higher-gain K2 reacts harder to a step in the measurement."
        ),
    }


def paper_claims(data: ReportData) -> list[dict]:
    results = data["scenarios"]
    return [
        servo_claim(results, data["servo_prediction_mm"]),
        regulatory_claim(results),
        delay_claim(results, data["delay_limits"]),
        spectrum_claim(results),
        imc_claim(results),
        k2_claim(data["k2"]),
    ]


# ---- Quanser's specifications ----------------------------------------------------------------
def spec_claims(specs: dict) -> list[dict]:
    """The current loop's and PIV's designed step responses against the twin's, explained by
    the linear decomposition of ``scenarios.specs``."""
    current = by_slug(specs["current_step"])
    small, large = current["step-0.1a"][1], current["step-1a"][1]
    c = specs["current_loop_linear"]
    ok = (
        abs(small["overshoot_pct"] - c["spec"]["overshoot_pct"]) <= 1.0
        and abs(small["peak_time_s"] - c["spec"]["peak_time_s"]) <= 0.002
    )
    piv = by_slug(specs["step"])["piv"][1]
    slewed = next(iter(by_slug(specs["step_slew_limited"]).values()))[1]
    p = specs["piv_linear"]
    twin_mean = (piv["up_overshoot_pct"] + piv["down_overshoot_pct"]) / 2
    settles = [piv["up_settling_time_s"], piv["down_settling_time_s"]]
    settle_ok = None not in settles and all(abs(s - p["spec"]["settling_time_s"]) <= 0.05 for s in settles)
    over_ok = max(piv["up_overshoot_pct"], piv["down_overshoot_pct"]) <= p["spec"]["overshoot_pct"] + 1.0
    poles = p["linear_poles"]
    return [
        {
            "section": "Quanser",
            "claim": (
                f"Current loop (PI by pole placement): {c['spec']['overshoot_pct']:g} % overshoot, "
                f"{c['spec']['peak_time_s'] * 1e3:g} ms peak time"
            ),
            "twin": (
                f"0.1 A step (linear): {small['overshoot_pct']:.1f} % at {small['peak_time_s'] * 1e3:.0f} ms; "
                f"1 A step: {large['overshoot_pct']:.1f} % at {large['peak_time_s'] * 1e3:.0f} ms"
            ),
            "verdict": "reproduced" if ok else "not reproduced",
            "reason": (
                f"The design places the poles alone ({c['poles_only']['overshoot_pct']:.1f} %, "
                f"{c['poles_only']['peak_time_s'] * 1e3:.0f} ms). The PI's zero lifts the continuous loop to "
                f"{c['continuous_with_zero']['overshoot_pct']:.1f} % at "
                f"{c['continuous_with_zero']['peak_time_s'] * 1e3:.1f} ms, and the 1 kHz implementation (a "
                f"forward-Euler integral and the held voltage) to {c['discrete_linear']['overshoot_pct']:.1f} % "
                f"at {c['discrete_linear']['peak_time_s'] * 1e3:.0f} ms: the twin's linear step shows exactly "
                f"that. A 1 A step asks K_p·1 A = 220 V of a ±24 V amplifier: the current slews at 24 V/L_c, "
                "which hides the overshoot and slows the peak."
            ),
        },
        {
            "section": "Quanser",
            "claim": (
                f"PIV position loop: {p['spec']['overshoot_pct']:g} % overshoot, "
                f"{p['spec']['settling_time_s']:g} s 2 % settling, third pole at {p['spec']['p0_rad_s']:g} rad/s"
            ),
            "twin": (
                f"±1 mm steps at 6 mm: {piv['up_overshoot_pct']:.1f} % (up) / {piv['down_overshoot_pct']:.1f} % "
                f"(down), settling {seconds(settles[0])} / {seconds(settles[1])}; slew-limited to 5 mm/s: "
                f"{slewed['up_overshoot_pct']:.1f} % / {slewed['down_overshoot_pct']:.1f} %"
            ),
            "verdict": verdict(over_ok + settle_ok, 2),
            "reason": (
                f"The placed poles alone overshoot {p['poles_only']['overshoot_pct']:.1f} % (the third pole "
                f"damps the 5 % pair). PIV's zeros, from K_ff·r + K_p·e + K_i·∫e acting on the reference, lift "
                f"the continuous loop to {p['continuous_with_zeros']['overshoot_pct']:.1f} %. On the twin the "
                f"current loop's lag moves the third pole from −{p['spec']['p0_rad_s']:g} to "
                f"−{abs(poles['third_pole_rad_s']):.0f} rad/s and the pair to ω_n = {poles['pair_omega_n_rad_s']:.1f} "
                f"rad/s, ζ = {poles['pair_zeta']:.2f}: the linearised loop predicts "
                f"{p['discrete_linear']['overshoot_pct']:.1f} % and {seconds(p['discrete_linear']['settling_time_s'])} "
                f"settling, the nonlinear twin averages {twin_mean:.1f} % (up and down differ because ω_b is "
                f"larger at 5 mm than at 7 mm). The slew limit turns each 2 mm edge into a 0.4 s ramp, which "
                f"excites the zeros less: the linear loop predicts "
                f"{p['discrete_linear_slew_limited']['overshoot_pct']:.1f} %."
            ),
        },
    ]


# ---- beyond the paper ----------------------------------------------------------------------------
def comparison_table(data: ReportData) -> list[dict]:
    """One row per controller: servo, regulatory, delay margin and Monte-Carlo numbers (SI-ish
    units in the keys).  The EIMC is the paper's λ = 0.2 s."""
    results = data["scenarios"]
    servo, regulatory = by_slug(results["compare"]), by_slug(results["regulatory"])
    analysis = {row["controller"]: row for row in data["analysis"] if row["label"] != "EIMC, λ = 0.17 s"}
    rows = []
    for name in data["controllers"]:
        servo_run = servo.get(name)
        reg = regulatory.get("lambda-0.2" if name == "eimc" else name)
        mc = data["mismatch"]["summary"][name]
        a = analysis[name]
        rows.append(
            {
                "controller": name,
                "label": mc["label"],
                "servo_rms_mm": servo_run[1].get("tracking_rms_error_mm") if servo_run else None,
                "servo_p2p_mm": servo_run[1].get("tracking_p2p_error_mm") if servo_run else None,
                "regulatory_peak_mm": reg[1].get("peak_deviation_mm") if reg else None,
                "regulatory_iae_mm_s": reg[1].get("iae_mm_s") if reg else None,
                "delay_margin_ms": a.get("delay_margin_ms"),
                "phase_margin_deg": a.get("phase_margin_deg"),
                "largest_stable_delay_ms": data["delay_limits"]["largest_stable_delay_ms"].get(name),
                "largest_delay_kept_ms": data["delay_map"]["largest_delay_kept_ms"].get(name),
                "mismatch_kept": mc["kept"],
                "mismatch_liftable": mc["liftable"],
                "mismatch_runs": mc["runs"],
                "mismatch_median_rms_mm": mc["median_rms_mm"],
            }
        )
    return rows


#: (key, what it measures, smaller is better)
COMPARED = (
    ("servo_rms_mm", "servo tracking RMS error", True),
    ("regulatory_peak_mm", "regulatory peak deviation", True),
    ("regulatory_iae_mm_s", "regulatory IAE", True),
    ("delay_margin_ms", "delay margin", False),
    ("mismatch_median_rms_mm", "median tracking RMS under plant mismatch", True),
)


def beyond_verdicts(table: list[dict]) -> list[dict]:
    """For each controller beyond the paper: where it beats both of the paper's and where not."""
    paper = {row["controller"]: row for row in table if row["controller"] in ("eimc", "piv")}
    out = []
    for row in table:
        if row["controller"] in paper:
            continue
        better: list[str] = []
        worse: list[str] = []
        for key, what, smaller in COMPARED:
            mine, theirs = row[key], [p[key] for p in paper.values()]
            if mine is None or None in theirs:
                continue
            wins = all((mine < t) if smaller else (mine > t) for t in theirs)
            (better if wins else worse).append(
                f"{what} {_fmt(key, mine)} (EIMC {_fmt(key, paper['eimc'][key])}, PIV {_fmt(key, paper['piv'][key])})"
            )
        kept = f"it kept {row['mismatch_kept']} of {row['mismatch_liftable']} liftable mismatched plants"
        out.append(
            {
                "controller": row["controller"],
                "label": row["label"],
                "verdict": (
                    "better than both of the paper's controllers on " + "; ".join(better)
                    if better
                    else "better than neither of the paper's controllers on any measure"
                ),
                "not_better": ("not better than both on " + "; ".join(worse)) if worse else "",
                "mismatch": kept,
            }
        )
    return out


def _fmt(key: str, value: float) -> str:
    unit = "ms" if key.endswith("_ms") else "mm·s" if key.endswith("_mm_s") else "mm"
    return f"{value:.3g} {unit}"
