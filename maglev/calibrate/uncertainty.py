"""What the fit knows at its optimum: intervals and correlations, and what K_m and M share.

Uncertainty: covariance = s²·(JᵀJ)⁻¹ at the optimum, s² = ‖r‖²/(N − n), n counting the
initial states too; the constants' block is s²·S⁻¹, S = J_θᵀ(I − P_s)J_θ the Schur complement
of the states' block of JᵀJ.  95 % intervals: Student's t with N − n degrees of freedom, by the
delta method for θ = ln c, widened by the effective sample size n_eff = n/(1 + 2·Σ_k ρ_k) the
residuals' autocorrelation gives, and by a bootstrap over blocks of windows when that is wider
(a drift, a slow model error); the offset's also by a systematic bound for the post: the
resting samples are predicted halfway between a rig's hard stop and the twin's 2 µm contact
sink, so half the sink is added to the offset's half-width (linearly: a bound, not a noise)
and √2·sink/2/Δt to the drift's (two rests Δt apart).  The motion's constants (K_m, M, the
gain) are widened by ``MOTION_FACTOR``, calibrated on recordings of an independent rig.  A
current that barely moves (its residual under ``STILL_CURRENT_RATIO`` of the ADC's floor: a rig
at its rail) is not dithered by its own changes, so its ADC's rounding is a bias, not a noise:
the shift half a count of it makes in the constants, S⁻¹·J̃ᵀ·b, is added to their half-widths
as a systematic bound.  They still assume the model's structure: ``verdict`` says when the
residual is far above what the sensor explains, and then they are not to be trusted.

Identifiability: K_m and M enter the motion only as K_m/M (the acceleration is
g − (K_m/M)·I²/(2x_b²); the equilibrium current x_b·√(2·M·g/K_m) is the same ratio), so one of
them must be held: the default fits K_m with M at the model's value (a user weighs the ball:
``fixed={"mass_kg": …}``).  ``confound_at`` shows it: with both free, the correlation of their
estimates, from the Jacobian at the optimum, is +1 (scaling both changes nothing).  The
sensor's offset is pinned by the ball resting on the post (x_b = T_b); its gain and K_m/M by
the motion: across the gaps flown, the equilibrium current x_b·√(2Mg/K_m) and the current's
pull on the ball, 2g/I per ampere, separate them, with the correlation the report shows.  A
recording without the ball on the post leaves gain, offset and K_m nearly confounded
(|correlations| of 0.996 to 1 on the servo pattern): record from the post, or hold the offset.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.stats

from maglev.calibrate.constants import DRIFT_NAME, LINEAR
from maglev.calibrate.shooting import Shooting, post_sink_m
from maglev.calibrate.verdict import noise_floor

#: Blocks of the window bootstrap: consecutive windows over this long [s] resampled together,
#: so a correlation slower than a window (a drift) is in the spread.
BLOCK_S = 0.6
#: Draws of the bootstrap over blocks of windows.
BOOTSTRAP_DRAWS = 4000
#: Lags of the residual's autocorrelation counted in the effective sample size [samples].
MAX_LAG = 20
#: The motion's constants (K_m, M, the sensor's gain: correlated −0.97 with each other) have
#: intervals this much wider than the formulas give, calibrated on recordings of the independent
#: rig (``tests/support/independent.py``, issue #36's 20 random rigs, seed 36): there K_m's
#: interval held the truth in 16 of 20, its four misses 1.27–1.43 half-widths out, and the
#: gain's in 17 (1.02–1.22); the formulas know the noise, not the twin's small differences from a
#: rig (its soft post, its RK4 step), which the motion's constants feel first.  Checked on a fresh
#: set of rigs (another seed): docs/calibration.md.
MOTION_FACTOR = 1.5
MOTION_NAMES = ("km", "mass_kg", "sensor_gain_mm_per_V")
#: A current residual under this fraction of the current ADC's floor q_I/√12 is a current
#: that barely moves: its rounding is a bias (half a count), bounded systematically.
STILL_CURRENT_RATIO = 0.5


def _row_times(problem: Shooting) -> np.ndarray:
    """The time of every row of the residual [s]: gap rows, current rows, post rows."""
    t = problem.recording.time_s
    return np.concatenate([t[problem.index[problem.air]].ravel(), t[problem.index].ravel(), t[problem.post]])


def autocorrelation(series: np.ndarray, max_lag: int) -> np.ndarray:
    """ρ_k, k = 1 … max_lag, of residuals (windows × samples), pooled over the windows."""
    if series.size == 0 or series.shape[1] < 2:
        return np.zeros(0)
    centred = series - series.mean(axis=1, keepdims=True)
    variance = float(np.sum(centred * centred))
    if variance <= 0:
        return np.zeros(0)
    lags = range(1, min(max_lag, series.shape[1] - 1) + 1)
    return np.array([float(np.sum(centred[:, k:] * centred[:, :-k])) / variance for k in lags])


def variance_inflation(rho: np.ndarray, length: int) -> float:
    """n/n_eff = 1 + 2·Σ_k (1 − k/W)·ρ_k over the lags until ρ first drops below 0 (≥ 1)."""
    total = 0.0
    for k, value in enumerate(rho, start=1):
        if value <= 0:
            break
        total += (1 - k / length) * value
    return max(1.0, 1 + 2 * total)


def uncertainty_at(problem: Shooting, z: np.ndarray, seed: int = 0) -> dict:
    """Covariance of the constants at the optimum three ways, and 95 % half-widths in
    ``QUANTITIES`` units (θ = ln c: σ_c = c·σ_θ; the offset as it is):

    - classical, s²·S⁻¹ (S the marginal information), times n/n_eff from the residuals'
      autocorrelation within the windows (``variance_inflation``), with Student's t;
    - a bootstrap over blocks of windows (``BLOCK_S``): the linearised estimate
      θ* = θ̂ + S⁻¹·Σ_b w_b·g_b, g_b = J̃_bᵀ·r_b the block's score (the windows' states projected
      out), w_b = ±1 (the wild score bootstrap), its 2.5–97.5 % spread;

    the half-width reported is the larger.  Also the correlation matrix and the diagnostics."""
    r = problem.residual(z)
    dof = r.size - z.size
    s2 = float(r @ r) / dof
    names = problem.names
    gap_rows = problem.n_air * problem.length
    gap_residual = r[:gap_rows].reshape(problem.n_air, problem.length)
    current_residual = r[gap_rows : gap_rows + problem.n_windows * problem.length].reshape(
        problem.n_windows, problem.length
    )
    rho_gap, rho_current = autocorrelation(gap_residual, MAX_LAG), autocorrelation(current_residual, MAX_LAG)
    inflation = max(variance_inflation(rho_gap, problem.length), variance_inflation(rho_current, problem.length))
    out = {
        "s2": s2,
        "dof": dof,
        "inflation": inflation,
        "lag1_gap": float(rho_gap[0]) if rho_gap.size else math.nan,
        "lag1_current": float(rho_current[0]) if rho_current.size else math.nan,
        "blocks": 0,
    }
    if not names:
        return out | {
            "ci95": {},
            "std": {},
            "ci95_classical": {},
            "ci95_bootstrap": {},
            "correlation": np.empty((0, 0)),
        }
    projected = problem.projected_columns(z)
    information = projected.T @ projected
    inverse = np.linalg.pinv(information)
    classical = s2 * inverse * inflation
    block = np.floor(_row_times(problem) / BLOCK_S).astype(int)
    _, block = np.unique(block, return_inverse=True)
    scores = np.zeros((int(block.max()) + 1, len(names)))
    np.add.at(scores, block, projected * r[:, None])
    scores -= scores.mean(axis=0)  # the score sums to zero at the optimum; the rest is its spread
    blocks = scores.shape[0]
    rng = np.random.default_rng(seed)
    signs = rng.choice((-1.0, 1.0), size=(BOOTSTRAP_DRAWS, blocks))
    draws = (signs @ scores) @ inverse.T * math.sqrt(blocks / max(blocks - 1, 1))
    low, high = np.percentile(draws, (2.5, 97.5), axis=0)
    boot_half = (high - low) / 2
    t = float(scipy.stats.t.ppf(0.975, dof))
    sd = np.sqrt(np.diag(classical))
    half_theta = np.maximum(t * sd, boot_half)
    half_theta = half_theta * np.array([MOTION_FACTOR if name in MOTION_NAMES else 1.0 for name in names])
    floor_current = noise_floor()[1]
    if problem.sigma[1] < STILL_CURRENT_RATIO * floor_current:  # half a count of the current's ADC, a bias
        bias = np.zeros(r.size)
        rows = slice(gap_rows, gap_rows + problem.n_windows * problem.length)
        bias[rows] = floor_current * math.sqrt(12) / 2 / problem.sigma[1]
        half_theta = half_theta + np.abs(inverse @ (projected.T @ bias))
        out["still_current"] = True
    robust = np.cov(draws, rowvar=False).reshape(len(names), len(names))
    covariance = np.where(np.outer(t * sd >= boot_half, t * sd >= boot_half), classical, robust)
    scale = np.sqrt(np.clip(np.diag(covariance), 1e-300, None))
    constants = problem.constants(z[: problem.p])
    std, ci95, ci_classical, ci_boot = {}, {}, {}, {}
    # the post: a rig's hard stop at T_b, the twin's ball 2 µm into it; the rest is predicted
    # halfway, so half the sink bounds the offset the samples on the post pin (a systematic error)
    bound_mm = abs(post_sink_m()) / 2 * 1e3 if problem.post.size else 0.0
    for j, name in enumerate(names):
        linear = name in LINEAR
        unit = 1.0 if linear else getattr(constants, name)  # θ = ln c: σ_c = c·σ_θ
        ci95[name] = float(unit * half_theta[j])
        if name == "sensor_offset_mm":
            ci95[name] = ci95[name] + bound_mm
        elif name == DRIFT_NAME and problem.post.size:  # two rests, each uncertain by the bound, Δt apart
            span_s = float(np.ptp(problem.recording.time_s[problem.post]))
            if span_s > 0:
                ci95[name] = ci95[name] + math.sqrt(2) * bound_mm / span_s
        std[name] = ci95[name] / t
        ci_classical[name] = float(unit * t * sd[j])
        ci_boot[name] = float(unit * boot_half[j])
    correlation = covariance / np.outer(scale, scale)
    np.fill_diagonal(correlation, 1.0)
    return out | {
        "ci95": ci95,
        "std": std,
        "ci95_classical": ci_classical,
        "ci95_bootstrap": ci_boot,
        "correlation": np.clip(correlation, -1, 1),
        "blocks": blocks,
    }


def score_tests(problem: Shooting, z: np.ndarray, names: Sequence[str], inflation: float) -> dict[str, tuple]:
    """The score (Lagrange-multiplier) test for each of ``names``, a term the fit left out at its
    held value: with g its column and P the projection on the fitted constants' (the windows'
    states projected out of both), the step the residual asks of it is δ = −gᵀr/(gᵀ(I − P)g) [its
    unit] and its t statistic δ/σ, σ² = s²·(n/n_eff)/(gᵀ(I − P)g).  Returns {name: (δ, t)}."""
    r = problem.residual(z)
    s2 = float(r @ r) / (r.size - z.size)
    fitted = problem.projected_columns(z) if problem.p else None
    out = {}
    for name in names:
        g = problem.projected_columns(z, (name,))[:, 0]
        if fitted is not None:
            g = g - fitted @ np.linalg.lstsq(fitted, g, rcond=None)[0]
        information = float(g @ g)
        if information <= 0:
            out[name] = (0.0, 0.0)
            continue
        step = -float(g @ r) / information  # r(δ) ≈ r + g·δ is least at δ = −gᵀr/gᵀg
        out[name] = (step, step / math.sqrt(s2 * inflation / information))
    return out


def drift_test(problem: Shooting, z: np.ndarray, inflation: float) -> tuple[float, float]:
    """The score (Lagrange-multiplier) test for a linear drift ẋ_o of the sensor's offset the fit
    left out: with g the drift's column and P the projection on the fitted constants' (the
    windows' states projected out of both), the drift the residual shows is
    ẋ_o = gᵀr/(gᵀ(I − P)g) [mm/s], its t statistic ẋ_o/σ, σ² = s²·n/n_eff/(gᵀ(I − P)g).
    Returns (ẋ_o [mm/s], t)."""
    return score_tests(problem, z, (DRIFT_NAME,), inflation)[DRIFT_NAME]


def confound_at(problem: Shooting, z: np.ndarray, fitted: Sequence[str]) -> dict | None:
    """What the data say of K_m and M together: the information S on the fitted constants and
    the one held, at the optimum.  Its weakest direction (the eigenvector of its smallest
    eigenvalue, in ln K_m and ln M) and the correlation S⁻¹ gives them; S is singular in
    exact arithmetic, so S⁻¹ is taken by eigen-decomposition with every eigenvalue kept
    (floored at ε²·λ_max): its weak direction then dominates, as it would with any prior."""
    if "km" in fitted:
        partner, name = "mass_kg", "km"
    elif "mass_kg" in fitted:
        partner, name = "km", "mass_kg"
    else:
        return None
    columns = tuple(fitted) + (partner,)
    eigenvalues, vectors = np.linalg.eigh(problem.marginal_information(z, columns))
    floored = np.maximum(eigenvalues, np.finfo(float).eps ** 2 * eigenvalues[-1])
    covariance = (vectors / floored) @ vectors.T
    i, j = columns.index("km"), columns.index("mass_kg")
    correlation = covariance[i, j] / math.sqrt(covariance[i, i] * covariance[j, j])
    weakest = vectors[:, 0] * np.sign(vectors[i, 0] or 1.0)
    with np.errstate(over="ignore", divide="ignore"):  # a singular S is the point: its condition is inf
        condition = float(eigenvalues[-1] / eigenvalues[0]) if eigenvalues[0] > 0 else math.inf
    constants = problem.constants(z[: problem.p])
    return {
        "pair": f"{name}, {partner}",
        "correlation": float(np.clip(correlation, -1, 1)),
        "condition_number": condition,
        "weakest_direction_ln_km": float(weakest[i]),
        "weakest_direction_ln_mass": float(weakest[j]),
        "ratio_km_per_kg": constants.km / constants.mass_kg,
    }
