"""Which rung of the plant's ladder a recording needs: the ideal law, or a term beyond it.

The ideal law is fitted first.  Each term of the ladder the fit left out (``LADDER_NAMES``: the
force law's gap offset x_0 and exponent n, K_m's saturation β, the gap-dependent inductance L_1,
the coil's drift Ṙ_c, the sensor's quadratic term c) is then scored at that optimum by the
score test (``uncertainty.score_tests``): the step δ the residual asks of it, beyond what the
fitted constants and the windows' states absorb, and its t statistic.  The terms whose |t|
exceeds ``SCORE_T`` (at most ``MAX_RUNGS``, the largest first) are each fitted as a rung, the
ideal law plus that term, from the ideal optimum, with the ideal fit's channel weights, and
compared by the likelihood ratio

    LR_k = (‖r_ideal‖² − ‖r_k‖²)/(s²·n/n_eff)     (≈ t² for one term; χ²₁ under the ideal law)

against the Bayesian information criterion's price of one parameter, ln(N_eff), N_eff = N·n_eff/n
the residual's independent samples: a rung is called for when ΔBIC = ln N_eff − LR_k <
−``BIC_MARGIN`` (Kass and Raftery's "very strong" evidence) and it predicts the held-out span no
worse than the ideal law.  The rung with the largest LR is chosen when the runner-up's LR is
``BIC_MARGIN`` below it; otherwise the recording cannot tell the terms apart (the force law's
exponent, K_m's saturation and a quadratic sensor bend the same way over a servo pattern's gaps)
and the verdict says so, naming them.

A term the recording cannot identify at all (its score-test interval, ±1.96·σ_δ, wider than
``PLAUSIBLE``, the size a rig's term has) is named in a note with what it would do to the fitted
constants, and that move is added to their intervals (``widened``): the ideal law's values hold
only if it is absent, their intervals whether it is absent or of a rig's size.  A gap offset is the usual one: a
ball at x_b under F ∝ 1/(x_b + x_0)² moves as an ideal ball at x_b + x_0 would, so only the post
tells them apart, and the sensor's gain and K_m absorb the rest.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from maglev.calibrate.constants import LADDER_NAMES, LINEAR, QUANTITIES
from maglev.calibrate.shooting import Shooting, solve
from maglev.calibrate.uncertainty import score_tests

#: A term is fitted as a rung when its score test's |t| exceeds this.
SCORE_T = 5.0
#: At most this many rungs are fitted (the largest |t| first).
MAX_RUNGS = 3
#: ΔBIC beyond which a rung is called for, and the margin by which it must beat the runner-up.
BIC_MARGIN = 10.0
#: A held-out gap NRMSE this much above the ideal law's rejects a rung (an over-fit).
HOLDOUT_TOLERANCE = 0.01
#: A rung's fit starts at the ideal optimum: at most this many evaluations.
RUNG_EVALUATIONS = 30

#: The size a rig's term has, in its unit (the issue's four rigs, and published electromagnets'
#: departures; docs/plant.md): a term the recording cannot pin within this is named.
PLAUSIBLE = {
    "force_gap_offset_mm": 0.3,
    "force_exponent": 0.2,
    "km_saturation_per_A2": 0.03,
    "inductance_gap_H": 0.1,
    "coil_resistance_drift_ohm_per_s": 0.01,
    "sensor_quadratic_per_mm": 0.004,
}

#: The names a verdict gives each term.
WORDS = {
    "force_gap_offset_mm": "the force law's gap offset x₀",
    "force_exponent": "the force law's exponent n",
    "km_saturation_per_A2": "K_m's saturation β",
    "inductance_gap_H": "the gap-dependent inductance L₁",
    "coil_resistance_drift_ohm_per_s": "the coil resistance's drift Ṙ_c",
    "sensor_quadratic_per_mm": "the sensor's quadratic term c",
}


@dataclass(frozen=True)
class Rung:
    """One rung fitted: the term, its score test at the ideal optimum and its fit's likelihood ratio."""

    name: str
    score_step: float
    score_t: float
    likelihood_ratio: float
    value: float
    holdout_nrmse_gap: float


@dataclass(frozen=True)
class Ladder:
    """What the recording said of the ladder: every term's score test, the rungs fitted, the one chosen."""

    scores: dict[str, tuple[float, float]]
    rungs: tuple[Rung, ...]
    chosen: str | None
    ambiguous: tuple[str, ...]
    bic_price: float
    ideal_holdout_nrmse_gap: float
    unidentified: dict[str, dict] = field(default_factory=dict)
    #: the terms the scores call for, largest first (when the rungs were not fitted: the suspects)
    called: tuple[str, ...] = ()

    @property
    def needs_term(self) -> bool:
        """The ideal law is rejected: some rung is called for (chosen or ambiguous)."""
        return self.chosen is not None or bool(self.ambiguous)

    def summary(self) -> dict:
        return {
            "scores": {name: {"step": step, "t": t} for name, (step, t) in self.scores.items()},
            "rungs": [rung.__dict__ for rung in self.rungs],
            "chosen": self.chosen,
            "ambiguous": list(self.ambiguous),
            "bic_price": self.bic_price,
            "ideal_holdout_nrmse_gap": self.ideal_holdout_nrmse_gap,
            "unidentified": self.unidentified,
            "called": list(self.called),
        }


def extended(problem: Shooting, z: np.ndarray, name: str) -> tuple[Shooting, np.ndarray]:
    """The rung ``problem`` + ``name``, with the ideal weights, and its unknowns at the ideal optimum."""
    wider = Shooting(
        problem.recording,
        problem.batch,
        (*problem.names, name),
        problem.reference,
        *problem.sigma,
        problem.post,
        drift_mm_per_s=problem.drift_mm_per_s,
        drift_origin_s=problem.mid_time_s,
    )
    start = np.concatenate([wider.theta(problem.constants(z[: problem.p])), z[problem.p :]])
    return wider, start


def _sensitivity(problem: Shooting, z: np.ndarray, name: str) -> dict[str, float]:
    """How the fitted constants move per unit of ``name`` held wrong: the regression of its column
    on theirs (the windows' states projected out), Δθ = −(J_fᵀJ_f)⁻¹J_fᵀg, as relative changes
    (or in their units for the linear ones) per ``PLAUSIBLE[name]``."""
    fitted = problem.projected_columns(z)
    g = problem.projected_columns(z, (name,))[:, 0]
    moves = -np.linalg.lstsq(fitted, g, rcond=None)[0] * PLAUSIBLE[name]
    return {n: float(m) for n, m in zip(problem.names, moves)}


def choose(rungs: Sequence[Rung], price: float, ideal_holdout: float) -> tuple[str | None, tuple[str, ...]]:
    """(the rung chosen, or None; the rungs the recording cannot tell apart, or ()): a rung is
    called for when ln N_eff − LR < −``BIC_MARGIN`` and its held-out NRMSE is within
    ``HOLDOUT_TOLERANCE`` of the ideal law's; the best is chosen when every other called-for rung's
    LR is ``BIC_MARGIN`` below it."""
    worthy = sorted(
        (
            r
            for r in rungs
            if price - r.likelihood_ratio < -BIC_MARGIN
            and r.holdout_nrmse_gap <= ideal_holdout * (1 + HOLDOUT_TOLERANCE)
        ),
        key=lambda r: -r.likelihood_ratio,
    )
    if not worthy:
        return None, ()
    rivals = tuple(r.name for r in worthy if worthy[0].likelihood_ratio - r.likelihood_ratio < BIC_MARGIN)
    return (rivals[0], ()) if len(rivals) == 1 else (None, rivals)


def climb(
    problem: Shooting,
    z: np.ndarray,
    inflation: float,
    holdout: Callable[[Shooting, np.ndarray], float],
    exclude: Sequence[str] = (),
    on_evaluation=None,
    fit_rungs: bool = True,
) -> tuple[Ladder, Shooting, np.ndarray]:
    """Score every term at the ideal optimum ``z``, fit the called-for rungs, choose (module
    docstring).  ``holdout(problem, z)`` is a fit's held-out gap NRMSE.  Without ``fit_rungs``
    (the ideal law's residual is far above the noise floor already: a unit, a constant held
    wrong) only the scores.  Returns the ladder and the chosen rung's problem and unknowns (the
    ideal ones when no rung is chosen)."""
    terms = [name for name in LADDER_NAMES if name not in problem.names and name not in exclude]
    scores = score_tests(problem, z, terms, inflation)
    r0 = problem.residual(z)
    s2 = float(r0 @ r0) / (r0.size - z.size)
    price = math.log(r0.size / inflation)
    called = sorted((n for n in terms if abs(scores[n][1]) > SCORE_T), key=lambda n: -abs(scores[n][1]))
    if not fit_rungs:
        return Ladder(scores, (), None, (), price, math.nan, {}, tuple(called)), problem, z
    ideal_holdout = holdout(problem, z)
    rungs: list[Rung] = []
    fits = {}
    for name in called[:MAX_RUNGS]:
        wider, start = extended(problem, z, name)
        zk, _ = solve(wider, start, on_evaluation, RUNG_EVALUATIONS)
        rk = wider.residual(zk)
        ratio = (float(r0 @ r0) - float(rk @ rk)) / (s2 * inflation)
        value = float(getattr(wider.constants(zk[: wider.p]), name))
        step, t = scores[name]
        rungs.append(Rung(name, step, t, ratio, value, holdout(wider, zk)))
        fits[name] = (wider, zk)
    chosen, ambiguous = choose(rungs, price, ideal_holdout)
    unidentified = {}
    for name in terms:
        step, t = scores[name]
        width = 1.96 * abs(step / t) if t else math.inf
        if name not in called and width > PLAUSIBLE[name]:
            unidentified[name] = {"ci95": width, "moves": _sensitivity(problem, z, name)}
    ladder = Ladder(scores, tuple(rungs), chosen, ambiguous, price, ideal_holdout, unidentified, tuple(called))
    best = chosen or (ambiguous[0] if ambiguous else None)
    if best is None:
        return ladder, problem, z
    return ladder, *fits[best]


def widened(ladder: Ladder, ci95: Mapping[str, float], values: Mapping[str, float]) -> dict[str, float]:
    """The fitted constants' intervals with what each term the recording cannot identify would
    move them at a rig's size (``PLAUSIBLE``) added, |Δc| on top of the statistical half-width:
    an interval then holds the truth whether the term is absent or as large as a rig's, rather
    than narrowly around a value that assumes it away (a gap offset's 0.3 mm moves the sensor's
    gain by about 2 %, a hundred times its statistical interval).  The moves are the ideal fit's:
    when a rung is chosen, its own term is not widened by the others (``unidentified`` is scored
    at the ideal optimum)."""
    out = dict(ci95)
    for found in ladder.unidentified.values():
        for name, move in found["moves"].items():
            if name in out:
                out[name] += abs(move) * (1.0 if name in LINEAR else abs(values[name]))
    return out


def _value(name: str, value: float) -> str:
    unit = QUANTITIES[name][0]
    return f"{value:.3g}" + ("" if unit == "1" else f" {unit}")


def verdict_text(ladder: Ladder, ci95: dict[str, float]) -> str | None:
    """What the verdict adds about the ladder (None when the ideal law stands unchallenged)."""
    rungs = {r.name: r for r in ladder.rungs}
    if ladder.chosen is not None:
        rung = rungs[ladder.chosen]
        others = [r for r in ladder.rungs if r.name != rung.name]
        rejected = "; ".join(f"with {WORDS[r.name]} instead, LR {r.likelihood_ratio:.3g}" for r in others)
        return (
            f"The ideal law F = K_m·I²/(2x²) leaves a systematic residual that {WORDS[rung.name]} removes "
            f"(score test t = {rung.score_t:.3g}; likelihood ratio {rung.likelihood_ratio:.3g} against the "
            f"information criterion's price {ladder.bic_price:.3g}; held-out gap NRMSE {rung.holdout_nrmse_gap:.3f} "
            f"against the ideal law's {ladder.ideal_holdout_nrmse_gap:.3f}): with "
            f"{ladder.chosen} = {_value(rung.name, rung.value)} ± {ci95.get(rung.name, math.nan):.2g}, it fits"
            + (f" ({rejected})." if rejected else ".")
        )
    if ladder.ambiguous:
        named = ", ".join(f"{WORDS[n]} (LR {rungs[n].likelihood_ratio:.3g})" for n in ladder.ambiguous)
        return (
            "The ideal law F = K_m·I²/(2x²) does NOT fit: it leaves a systematic residual a term beyond it "
            f"removes, but the recording cannot tell which: {named}, within the information criterion's margin "
            f"{BIC_MARGIN:g} of one another. The constants are given with the first; their intervals assume it. "
            "A recording over a wider range of gaps and currents separates them."
        )
    return None


def unidentified_notes(ladder: Ladder) -> list[str]:
    """A note for every term the recording cannot identify, with what it would do to the constants;
    when the rungs were not fitted, the terms the residual asks for most."""
    notes = []
    if ladder.called and not ladder.rungs:
        suspects = ", ".join(f"{WORDS[n]} (t = {ladder.scores[n][1]:+.3g})" for n in ladder.called[:MAX_RUNGS])
        notes.append(
            f"Beyond the ideal law the residual asks most for {suspects}; no rung was fitted, as the residual "
            "is far above the noise floor (a unit or a constant held wrong is likelier: check them first)."
        )
    for name, found in ladder.unidentified.items():
        shown = [n for n in ("km", "sensor_gain_mm_per_V", "sensor_offset_mm") if n in found["moves"]]
        moves = ", ".join(
            f"{n} by {found['moves'][n]:+.2g} {QUANTITIES[n][0]}"
            if n in LINEAR
            else f"{n} by {found['moves'][n] * 100:+.2g} %"
            for n in shown
        )
        notes.append(
            f"This recording cannot identify {WORDS[name]} (±{found['ci95']:.2g} {QUANTITIES[name][0]} at 95 %): "
            f"the constants assume it is off; {_value(name, PLAUSIBLE[name])} of it would move {moves or 'nothing'}, "
            "and their intervals include that move."
        )
    return notes
