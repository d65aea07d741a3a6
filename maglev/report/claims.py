"""The paper's and Quanser's claims, each a declared :class:`Claim`, judged on the twin's numbers.

A claim declares its section, what is claimed (the paper's numbers, or the design's, computed
from it), how the twin measures it, the tolerances it is judged with (each named, with its
value and where it comes from: the sensor, the design or the numerics) and its verdict
function.  :func:`assess` turns a claim and the report's data into the row the report shows:
section, claim, the twin's numbers (text with units), a verdict (``reproduced``, ``partly``,
``not reproduced``) decided from the numbers and the tolerances, and the reason, whose numbers
come from the model and the design too.  Runs are found by their variant's slug
(``lambda-0.2``, ``delay-30ms``, ``piv``), never by their display label.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from maglev.controllers.eimc import EIMC, THETA_RATIO_MAX
from maglev.controllers.piv import PIV as PIVController
from maglev.scenarios.compare import LOW_FREQUENCY_HZ
from maglev.scenarios.metrics import SETTLING_BAND
from maglev.scenarios.specs import designed_pair
from maglev.sim.analysis import frequency_grid
from maglev.sim.build import build_controller, design_plant
from maglev.sim.config import RunConfig
from maglev.sim.references import SERVO_CARRIER_HZ, SERVO_FASTEST_HZ
from maglev.twin.sensor import SensorParams

if TYPE_CHECKING:
    from maglev.report.measure import ReportData

Verdict = Literal["reproduced", "partly", "not reproduced"]


@dataclass(frozen=True)
class Tolerance:
    """A named margin a claim is judged with: its value, unit and where it comes from."""

    name: str
    value: float
    unit: str
    derivation: str

    def summary(self) -> dict[str, Any]:
        return {"name": self.name, "value": self.value, "unit": self.unit, "derivation": self.derivation}

    def text(self) -> str:
        return f"{self.name} = {self.value:.4g} {self.unit}: {self.derivation}"


@dataclass(frozen=True)
class Finding:
    """What the twin shows for a claim: its numbers, the verdict and why."""

    twin: str
    verdict: Verdict
    reason: str


@dataclass(frozen=True)
class Claim:
    """One claim: ``text(data)`` what is claimed (its numbers from the paper or the design),
    ``measured`` how the twin measures it, ``tolerances(data)`` what it is judged with, and
    ``judge(data, tolerances)`` the finding."""

    section: str
    text: Callable[[ReportData], str]
    measured: str
    tolerances: Callable[[ReportData], tuple[Tolerance, ...]]
    judge: Callable[[ReportData, tuple[Tolerance, ...]], Finding]


def assess(claim: Claim, data: ReportData) -> dict[str, Any]:
    """``claim`` judged on ``data``: the report's row (JSON-ready)."""
    tolerances = claim.tolerances(data)
    finding = claim.judge(data, tolerances)
    return {
        "section": claim.section,
        "claim": claim.text(data),
        "twin": finding.twin,
        "verdict": finding.verdict,
        "reason": finding.reason,
        "measured": claim.measured,
        "tolerances": [t.summary() for t in tolerances],
    }


# ---- tolerances --------------------------------------------------------------------------------
_SENSOR = SensorParams()

#: one ADC count of gap [mm], the smallest change the rig's sensor resolves
ADC_COUNT_MM = _SENSOR.count_m * 1e3

ADC_COUNT = Tolerance(
    "one ADC count",
    ADC_COUNT_MM,
    "mm",
    f"K_B·2·{_SENSOR.adc_range_V:g} V/2^{_SENSOR.adc_bits} = {_SENSOR.sensitivity_m_per_V * 1e3:g} mm/V · "
    f"{2 * _SENSOR.adc_range_V / 2**_SENSOR.adc_bits * 1e3:.2f} mV: the smallest change of gap the rig's sensor "
    "resolves",
)


def _grid_resolution() -> Tolerance:
    """The relative spacing of the frequency grid eq. (17)'s supremum is taken on."""
    omega = frequency_grid(1 / RunConfig().rate_hz)
    step = float(omega[1] / omega[0] - 1)
    return Tolerance(
        "the frequency grid's spacing",
        100 * step,
        "%",
        f"J is a supremum sampled on {omega.size} log-spaced frequencies, {100 * step:.2f} % apart: a smooth peak, "
        "damped by at least 0.05, falls between two of them by less than that",
    )


def _half_settling_band(what: str) -> Tolerance:
    return Tolerance(
        f"{what}: half the settling band",
        100 * SETTLING_BAND / 2,
        "% of the step",
        f"an overshoot closer than that to the specification stays inside the {SETTLING_BAND:.0%} band the "
        "response settles to",
    )


def _control_periods(rate_hz: float, n: int = 2) -> Tolerance:
    return Tolerance(
        "peak time: two control periods",
        n / rate_hz,
        "s",
        "the peak is read on the control grid (±1 period) and the held voltage delays the discrete loop by up "
        "to one more",
    )


def _pole_placement(specs: dict, key: str, unit: str, what: str) -> Tolerance:
    """How far the placed poles alone are from the specification they were placed for."""
    spec, poles = specs["piv_linear"]["spec"][key], specs["piv_linear"]["poles_only"][key]
    return Tolerance(
        f"{what}: the pole placement's own accuracy",
        abs(poles - spec),
        unit,
        f"the placed poles alone give {poles:.3g} {unit} for the specified {spec:g} {unit} (the third pole and "
        "the 2 % rule of thumb): the twin cannot be asked to be closer than the design",
    )


def _by_name(tolerances: tuple[Tolerance, ...]) -> dict[str, float]:
    return {t.name: t.value for t in tolerances}


# ---- helpers -----------------------------------------------------------------------------------
def by_slug(result) -> dict:
    """A scenario's runs by variant slug: slug → (RunResult, metrics)."""
    return {variant.slug: (run_result, metrics) for variant, run_result, metrics in result.runs}


def verdict(ok: int, total: int) -> Verdict:
    return "reproduced" if ok == total else "partly" if ok else "not reproduced"


def mm(x):
    return "—" if x is None else f"{x:.4f} mm"


def seconds(x):
    return "not recovered" if x is None else f"{x:.3f} s"


def ms(x):
    return "no" if x is None else f"{x:g} ms"


def status_text(result, metrics) -> str:
    status = result.outcome.status
    if status.ok:
        return f"stable, tracking peak-to-peak {mm(metrics.get('tracking_p2p_error_mm'))}"
    return f"{status} at {result.outcome.t_end_s:.3f} s"


def _design(config: RunConfig, kind: type[EIMC] | type[PIVController]) -> Any:
    """The design of ``config``'s controller, which must be a ``kind`` (the EIMC's, the PIV's)."""
    controller = build_controller(config)
    if not isinstance(controller, kind):
        raise TypeError(f"the report needs a {kind.__name__} here, not a {type(controller).__name__}")
    return controller.design


def _only(result):
    """The one run of a single-variant scenario: (RunResult, metrics)."""
    ((run_result, metrics),) = by_slug(result).values()
    return run_result, metrics


# ---- §6.1 servo --------------------------------------------------------------------------------
#: the paper's §6.1 numbers [mm]: the initial transient's maximum error, the tracking peak-to-peak
PAPER_SERVO_TRANSIENT_MM, PAPER_SERVO_P2P_MM = 0.014, 0.004


def _servo(data: ReportData, tolerances: tuple[Tolerance, ...]) -> Finding:
    run_result, m = _only(data["scenarios"]["servo"])
    config, count = run_result.config, _by_name(tolerances)["one ADC count"]
    lam = config.get("controller.lambda_s")
    transient, p2p = m["max_transient_error_mm"], m["tracking_p2p_error_mm"]
    ok = sum(
        x is not None and x <= claim + count
        for x, claim in ((transient, PAPER_SERVO_TRANSIENT_MM), (p2p, PAPER_SERVO_P2P_MM))
    )
    return Finding(
        twin=f"max transient error {mm(transient)}, tracking peak-to-peak {mm(p2p)} (EIMC, λ = {lam:g} s)",
        verdict=verdict(ok, 2),
        reason=(
            f"With a perfect model eq. (14) makes the EIMC's servo response P*·K1, a first-order lag of "
            f"λ = {lam:g} s, and eq. (37) moves at up to {SERVO_FASTEST_HZ:g} Hz. The linearised loop (the "
            f"implemented controller on the twin's linearisation at {config.setpoint_mm:g} mm) predicts "
            f"{data['servo_prediction_mm']:.3f} mm peak-to-peak for this very reference; the nonlinear twin gives "
            f"{mm(p2p)}. The paper's {PAPER_SERVO_P2P_MM:g} mm is {100 * PAPER_SERVO_P2P_MM / count:.0f} % of one ADC "
            f"count ({count:.4f} mm), below what the rig's sensor can resolve."
        ),
    )


SERVO = Claim(
    section="6.1",
    text=lambda data: (
        f"EIMC servo: max error {PAPER_SERVO_TRANSIENT_MM:g} mm in the initial transient, "
        f"{PAPER_SERVO_P2P_MM:g} mm peak-to-peak while tracking"
    ),
    measured="the servo scenario (eq. 37 from the post): the largest |r − x_b| before tracking starts and the "
    "peak-to-peak error while tracking, on the true gap",
    tolerances=lambda data: (ADC_COUNT,),
    judge=_servo,
)


# ---- §6.2 regulatory ---------------------------------------------------------------------------
def _lambdas(data: ReportData) -> tuple[float, float]:
    """The two λ's the regulatory scenario compares [s]: (the smaller, the larger)."""
    runs = by_slug(data["scenarios"]["regulatory"])
    small, large = (runs[slug][0].config.get("controller.lambda_s") for slug in ("lambda-0.17", "lambda-0.2"))
    return small, large


def _disturbance_mm(data: ReportData) -> float:
    return data["scenarios"]["regulatory"].runs[0][1].config.disturbance_output_mm


def _lambda_reason(a: dict, b: dict, lam_a: float, lam_b: float, size_mm: float, count_mm: float) -> str:
    """Why the two λ's compare as they do (a: the smaller λ, b: the larger), from the measured
    numbers; peaks closer than ``count_mm`` (one ADC count) are the same to the rig."""
    parts = []
    if a["iae_mm_s"] is not None and b["iae_mm_s"] is not None and a["iae_mm_s"] != b["iae_mm_s"]:
        slower = f"λ = {lam_b:g}" if b["iae_mm_s"] > a["iae_mm_s"] else f"λ = {lam_a:g}"
        parts.append(
            f"{slower} has the larger IAE. S_yd = (1 − P·K1)·G/(1 + G·K2) (eq. 15): a larger λ makes "
            "P·K1 slower, so (1 − P·K1) stays large over a wider band and the disturbance is removed "
            "more slowly."
        )
    if a["peak_deviation_mm"] is not None and b["peak_deviation_mm"] is not None:
        if abs(b["peak_deviation_mm"] - a["peak_deviation_mm"]) <= count_mm:
            parts.append(
                f"The two peaks differ by {abs(b['peak_deviation_mm'] - a['peak_deviation_mm']):.4f} mm, within one "
                f"ADC count ({count_mm:.4f} mm): the rig's sensor could not tell them apart."
            )
        elif b["peak_deviation_mm"] < a["peak_deviation_mm"]:
            parts.append(
                f"λ = {lam_b:g} has the smaller peak: K1's high-frequency gain τ₁/(λ·|K|) is larger for the "
                f"smaller λ, so λ = {lam_a:g} reacts harder to the sudden {size_mm:g} mm and overshoots more."
            )
        else:
            parts.append(f"λ = {lam_a:g} also has the smaller peak.")
    parts.append(
        f"The disturbance enters as {size_mm:g} mm added to the measured gap (the paper's wording); "
        "`--set disturbance=force` runs the physical variant."
    )
    return " ".join(parts)


def _regulatory(data: ReportData, tolerances: tuple[Tolerance, ...]) -> Finding:
    runs = by_slug(data["scenarios"]["regulatory"])
    a, b = runs["lambda-0.17"][1], runs["lambda-0.2"][1]
    lam_a, lam_b = _lambdas(data)
    count = _by_name(tolerances)["one ADC count"]
    peak_wins = None not in (a["peak_deviation_mm"], b["peak_deviation_mm"]) and (
        b["peak_deviation_mm"] < a["peak_deviation_mm"] - count
    )
    iae_wins = None not in (a["iae_mm_s"], b["iae_mm_s"]) and b["iae_mm_s"] < a["iae_mm_s"]
    return Finding(
        twin=(
            f"peak deviation {mm(a['peak_deviation_mm'])} (λ = {lam_a:g}) vs {mm(b['peak_deviation_mm'])} "
            f"(λ = {lam_b:g}); IAE {a['iae_mm_s']:.4f} vs {b['iae_mm_s']:.4f} mm·s; recovery "
            f"{seconds(a['recovery_time_s'])} vs {seconds(b['recovery_time_s'])}"
        ),
        verdict=verdict(peak_wins + iae_wins, 2),
        reason=_lambda_reason(a, b, lam_a, lam_b, _disturbance_mm(data), count),
    )


REGULATORY = Claim(
    section="6.2",
    text=lambda data: "λ = {1:g} rejects the {2:g} mm disturbance better than λ = {0:g}".format(
        *_lambdas(data), _disturbance_mm(data)
    ),
    measured="the regulatory scenario at both λ: the peak |x_b − r| and the IAE ∫|e|dt from the disturbance on "
    "(on one noise seed, so the noise's share of the IAE is common to both)",
    tolerances=lambda data: (ADC_COUNT,),
    judge=_regulatory,
)


# ---- §6.3 delay --------------------------------------------------------------------------------
#: the paper's §6.3 bound on the oscillation with 30 ms of delay [mm]
PAPER_DELAY_P2P_MM = 1.0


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


def _delay(data: ReportData, tolerances: tuple[Tolerance, ...]) -> Finding:
    runs, limits = by_slug(data["scenarios"]["delay"]), data["delay_limits"]
    (r10, m10), (r30, m30) = runs["delay-10ms"], runs["delay-30ms"]
    largest, searches = limits["largest_stable_delay_ms"], limits["retuned"]
    count = _by_name(tolerances)["one ADC count"]
    p2p = m30["tracking_p2p_error_mm"]
    within = m30["stable"] and p2p is not None and p2p <= PAPER_DELAY_P2P_MM + count
    design = _design(r30.config, EIMC)  # the EIMC as the 30 ms run designed it
    ratio = r30.config.delay_ms * 1e-3 / design.tau1_s
    first, last = sorted(searches, key=float)

    def searched(d):
        return f"{searches[d]['spectral_radius']:.4f} at {d} ms ({'stable' if searches[d]['stable'] else 'unstable'})"

    domain = (
        f"outside eq. (24)'s domain θ/τ₁ ≤ {THETA_RATIO_MAX:g}, so the paper's own K2 rule cannot be applied, and "
        f"K2 keeps its eq. (35) tuning"
        if ratio > THETA_RATIO_MAX
        else f"inside eq. (24)'s domain θ/τ₁ ≤ {THETA_RATIO_MAX:g}, but K2 keeps its eq. (35) tuning"
    )
    return Finding(
        twin=(
            f"{r10.config.delay_ms:g} ms: {status_text(r10, m10)}; {r30.config.delay_ms:g} ms: "
            f"{status_text(r30, m30)}. Linearised at {limits['setpoint_mm']:g} mm, the loop is stable up to "
            f"{ms(largest['eimc'])} added delay for the EIMC (model delay updated) and {ms(largest['piv'])} for PIV. "
            f"Re-tuning K2 and λ to minimise the spectral radius reaches {searched(first)} but no lower than "
            f"{searched(last)}"
        ),
        verdict="reproduced" if within else "not reproduced",
        reason=(
            f"A {r30.config.delay_ms:g} ms delay is {ratio:.1f} times the unstable pole's time constant "
            f"τ₁ = {design.tau1_s * 1e3:.1f} ms: {domain}. {_delay_reason(m30)} The delay sits on the current "
            "command, the input of the G = G*·e^(−θs) that the EIMC models."
        ),
    )


DELAY = Claim(
    section="6.3",
    text=lambda data: (
        f"With {by_slug(data['scenarios']['delay'])['delay-30ms'][0].config.delay_ms:g} ms added delay the "
        f"oscillations stay within {PAPER_DELAY_P2P_MM:g} mm"
    ),
    measured="the delay scenario (eq. 37 with the delay on the current command, model delay updated): whether "
    "the ball is kept and the tracking peak-to-peak error; the linearised loop's spectral radius and the most "
    "stable re-tuning of K2 and λ explain it",
    tolerances=lambda data: (ADC_COUNT,),
    judge=_delay,
)


# ---- §6.4 spectrum -----------------------------------------------------------------------------
def _spectrum(data: ReportData, tolerances: tuple[Tolerance, ...]) -> Finding:
    runs = by_slug(data["scenarios"]["compare"])
    cps = {slug: runs[slug][1].get("cps_at_1Hz_mm2") for slug in ("eimc", "piv") if slug in runs}
    have = len(cps) == 2 and None not in cps.values()
    lower = min(cps, key=cps.__getitem__) if have else None
    if lower == "piv":
        lam = runs["eimc"][0].config.get("controller.lambda_s")
        piv = _design(runs["piv"][0].config, PIVController)
        zeta, omega = designed_pair(piv)
        reason = (
            f"Below {LOW_FREQUENCY_HZ:g} Hz the EIMC's tracking is P*·K1 with a {lam:g} s lag, while Quanser's PIV "
            f"places its poles at {omega:.0f} rad/s and {piv.p0_rad_s:.0f} rad/s with a feed-forward that holds the "
            f"set-point statically, so PIV follows the {SERVO_CARRIER_HZ:g} Hz components of eq. (37) with the "
            "smaller error."
        )
    else:
        reason = f"The EIMC's error has less power below {LOW_FREQUENCY_HZ:g} Hz than PIV's."
    return Finding(
        twin=(
            f"CPS at {LOW_FREQUENCY_HZ:g} Hz: EIMC {cps['eimc']:.4g} mm², PIV {cps['piv']:.4g} mm²"
            if have
            else "a run was lost; no spectrum"
        ),
        verdict="reproduced" if lower == "eimc" else "not reproduced",
        reason=reason,
    )


SPECTRUM = Claim(
    section="6.4",
    text=lambda data: "EIMC has a lower low-frequency CPSD of the tracking error than PIV",
    measured=f"the compare scenario: the cumulative power spectrum of each tracking error at {LOW_FREQUENCY_HZ:g} Hz "
    "(Welch, Parseval-exact)",
    tolerances=lambda data: (),
    judge=_spectrum,
)


# ---- §3 conventional IMC -----------------------------------------------------------------------
def _imc(data: ReportData, tolerances: tuple[Tolerance, ...]) -> Finding:
    run_result, m = _only(data["scenarios"]["imc-unstable"])
    lost = not run_result.outcome.status.ok
    return Finding(
        twin=(
            f"{status_text(run_result, m)} after a {run_result.config.disturbance_output_mm:g} mm disturbance; the "
            f"gap deviation grew at {m['gap_growth_rate_1_s'] or math.nan:.1f} 1/s (ω_b = "
            f"{m['ball_pole_rad_s']:.1f} rad/s); the command changed by at most "
            f"{m['max_command_change_A'] * 1e3:.2f} mA"
        ),
        verdict="partly" if lost else "not reproduced",
        reason=(
            "IMC cannot hold the ball: with a perfect model its loop is the open loop Q·G (eq. 6), and the "
            "ball's unstable mode grows at ≈ ω_b until the ball is lost. What grows without bound is the "
            "ball's deviation, not the control signal, which barely moves before the loss."
        ),
    )


IMC = Claim(
    section="3",
    text=lambda data: "Conventional IMC goes unbounded on the unstable plant",
    measured="the imc-unstable scenario: whether the ball is lost, the growth rate of its deviation against the "
    "ball's pole ω_b = √(2g/x_b0), and the largest change of the command",
    tolerances=lambda data: (),
    judge=_imc,
)


# ---- §4.1 K2 -----------------------------------------------------------------------------------
def _k2(data: ReportData, tolerances: tuple[Tolerance, ...]) -> Finding:
    comparison = data["k2"]
    rule, best = comparison["rule"], comparison["optimum"]
    solves = rule["hinf_cost"] <= best["hinf_cost"] * (1 + _by_name(tolerances)["the frequency grid's spacing"] / 100)
    return Finding(
        twin=(
            f"eq. (17)'s cost is {rule['hinf_cost']:.3f} with the rule's K2 (K_c = {rule['kc_A_per_m']:.1f} A/m, "
            f"τ_c = {rule['tau_s'] * 1e3:.2f} ms) and {best['hinf_cost']:.3f} at the numerical optimum "
            f"(K_c = {best['kc_A_per_m']:.1f} A/m, τ_c = {best['tau_s'] * 1e3:.2f} ms)"
        ),
        verdict="reproduced" if solves else "not reproduced",
        reason=(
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
    )


K2 = Claim(
    section="4.1",
    text=lambda data: "K2's tuning rule, eqs. (24)–(25), solves the H∞ problem of eq. (17)",
    measured="eq. (17)'s J with the rule's K2 against the numerical optimum over (K_c, τ_c) on the implemented "
    f"loop at the {RunConfig().setpoint_mm:g} mm set-point (scenarios/eimc_tuning.py)",
    tolerances=lambda data: (_grid_resolution(),),
    judge=_k2,
)

#: the paper's claims, in the report's order
PAPER_CLAIMS = (SERVO, REGULATORY, DELAY, SPECTRUM, IMC, K2)


def paper_claims(data: ReportData) -> list[dict]:
    return [assess(claim, data) for claim in PAPER_CLAIMS]


# ---- Quanser's specifications ------------------------------------------------------------------
def _current_steps(specs: dict):
    """The current-step runs: (small, linear; large, on the rail), each (RunResult, metrics)."""
    current = by_slug(specs["current_step"])
    return current["step-0.1a"], current["step-1a"]


def _current_loop(data: ReportData, tolerances: tuple[Tolerance, ...]) -> Finding:
    specs = data["specifications"]
    (small_run, small), (large_run, large) = _current_steps(specs)
    c, limits = specs["current_loop_linear"], _by_name(tolerances)
    ok = (
        abs(small["overshoot_pct"] - c["spec"]["overshoot_pct"]) <= limits["overshoot: half the settling band"]
        and abs(small["peak_time_s"] - c["spec"]["peak_time_s"]) <= limits["peak time: two control periods"]
    )
    plant = design_plant(large_run.config.rate_hz)
    kp, rail = plant.current_loop().design.kp_V_per_A, plant.params.voltage_limit_V
    small_A, large_A = (r.config.get("controller.step_A") for r in (small_run, large_run))
    return Finding(
        twin=(
            f"{small_A:g} A step (linear): {small['overshoot_pct']:.1f} % at {small['peak_time_s'] * 1e3:.0f} ms; "
            f"{large_A:g} A step: {large['overshoot_pct']:.1f} % at {large['peak_time_s'] * 1e3:.0f} ms"
        ),
        verdict="reproduced" if ok else "not reproduced",
        reason=(
            f"The design places the poles alone ({c['poles_only']['overshoot_pct']:.1f} %, "
            f"{c['poles_only']['peak_time_s'] * 1e3:.0f} ms). The PI's zero lifts the continuous loop to "
            f"{c['continuous_with_zero']['overshoot_pct']:.1f} % at "
            f"{c['continuous_with_zero']['peak_time_s'] * 1e3:.1f} ms, and the {plant.rate_hz / 1e3:g} kHz "
            f"implementation (a forward-Euler integral and the held voltage) to "
            f"{c['discrete_linear']['overshoot_pct']:.1f} % at {c['discrete_linear']['peak_time_s'] * 1e3:.0f} ms: "
            f"the twin's linear step shows exactly that. A {large_A:g} A step asks K_p·{large_A:g} A = "
            f"{kp * large_A:.0f} V of a ±{rail:g} V amplifier: the current slews at {rail:g} V/L_c, which hides the "
            "overshoot and slows the peak."
        ),
    )


CURRENT_LOOP = Claim(
    section="Quanser",
    text=lambda data: "Current loop (PI by pole placement): {overshoot_pct:g} % overshoot, {ms:g} ms peak time".format(
        ms=data["specifications"]["current_loop_linear"]["spec"]["peak_time_s"] * 1e3,
        **data["specifications"]["current_loop_linear"]["spec"],
    ),
    measured="the current-step scenario, the ball on the post: the overshoot and peak time of the coil current, "
    "for a step small enough to stay off the rail and for one that reaches it",
    tolerances=lambda data: (
        _half_settling_band("overshoot"),
        _control_periods(_current_steps(data["specifications"])[0][0].config.rate_hz),
    ),
    judge=_current_loop,
)


def _piv(data: ReportData, tolerances: tuple[Tolerance, ...]) -> Finding:
    specs = data["specifications"]
    piv_run, piv = by_slug(specs["step"])["piv"]
    slewed = next(iter(by_slug(specs["step_slew_limited"]).values()))[1]
    p, limits = specs["piv_linear"], _by_name(tolerances)
    twin_mean = (piv["up_overshoot_pct"] + piv["down_overshoot_pct"]) / 2
    settles = [piv["up_settling_time_s"], piv["down_settling_time_s"]]
    settle_ok = None not in settles and all(
        abs(s - p["spec"]["settling_time_s"]) <= limits["settling time: the pole placement's own accuracy"]
        for s in settles
    )
    over_ok = (
        max(piv["up_overshoot_pct"], piv["down_overshoot_pct"])
        <= p["spec"]["overshoot_pct"] + limits["overshoot: the pole placement's own accuracy"]
    )
    poles, config = p["linear_poles"], piv_run.config
    centre, amplitude = config.setpoint_mm, config.square_amplitude_mm
    edge_mm = 2 * amplitude
    return Finding(
        twin=(
            f"±{amplitude:g} mm steps at {centre:g} mm: {piv['up_overshoot_pct']:.1f} % (up) / "
            f"{piv['down_overshoot_pct']:.1f} % (down), settling {seconds(settles[0])} / {seconds(settles[1])}; "
            f"slew-limited to {config.slew_mm_s:g} mm/s: {slewed['up_overshoot_pct']:.1f} % / "
            f"{slewed['down_overshoot_pct']:.1f} %"
        ),
        verdict=verdict(over_ok + settle_ok, 2),
        reason=(
            f"The placed poles alone overshoot {p['poles_only']['overshoot_pct']:.1f} % (the third pole "
            f"damps the {p['spec']['overshoot_pct']:g} % pair). PIV's zeros, from K_ff·r + K_p·e + K_i·∫e acting on "
            f"the reference, lift the continuous loop to {p['continuous_with_zeros']['overshoot_pct']:.1f} %. On the "
            f"twin the current loop's lag moves the third pole from −{p['spec']['p0_rad_s']:g} to "
            f"−{abs(poles['third_pole_rad_s']):.0f} rad/s and the pair to ω_n = {poles['pair_omega_n_rad_s']:.1f} "
            f"rad/s, ζ = {poles['pair_zeta']:.2f}: the linearised loop predicts "
            f"{p['discrete_linear']['overshoot_pct']:.1f} % and {seconds(p['discrete_linear']['settling_time_s'])} "
            f"settling, the nonlinear twin averages {twin_mean:.1f} % (up and down differ because ω_b is "
            f"larger at {centre - amplitude:g} mm than at {centre + amplitude:g} mm). The slew limit turns each "
            f"{edge_mm:g} mm edge into a {edge_mm / config.slew_mm_s:g} s ramp, which excites the zeros less: the "
            f"linear loop predicts {p['discrete_linear_slew_limited']['overshoot_pct']:.1f} %."
        ),
    )


PIV = Claim(
    section="Quanser",
    text=lambda data: (
        "PIV position loop: {overshoot_pct:g} % overshoot, {settling_time_s:g} s 2 % settling, third pole at "
        "{p0_rad_s:g} rad/s".format(**data["specifications"]["piv_linear"]["spec"])
    ),
    measured="the step scenario (a square wave about the design gap): PIV's overshoot and 2 % settling time, up "
    "and down edges apart, on the true gap",
    tolerances=lambda data: (
        _pole_placement(data["specifications"], "overshoot_pct", "%", "overshoot"),
        _pole_placement(data["specifications"], "settling_time_s", "s", "settling time"),
    ),
    judge=_piv,
)

#: Quanser's design specifications, in the report's order
SPEC_CLAIMS = (CURRENT_LOOP, PIV)


def spec_claims(specs: dict) -> list[dict]:
    """The current loop's and PIV's designed step responses against the twin's (``specs``: the
    report's ``specifications``), explained by the linear decomposition of ``scenarios.specs``."""
    data: ReportData = {"specifications": specs}
    return [assess(claim, data) for claim in SPEC_CLAIMS]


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
