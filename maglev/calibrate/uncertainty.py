"""What the fit knows at its optimum: intervals and correlations, and what K_m and M share.

Uncertainty: covariance = s²·(JᵀJ)⁻¹ at the optimum, s² = ‖r‖²/(N − n), n counting the
initial states too; the constants' block is s²·S⁻¹, S = J_θᵀ(I − P_s)J_θ the Schur complement
of the states' block of JᵀJ.  95 % intervals: Student's t with N − n degrees of freedom, by the
delta method for θ = ln c.  They assume white residuals and the model's structure.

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

from maglev.calibrate.shooting import Shooting


def uncertainty_at(problem: Shooting, z: np.ndarray) -> dict:
    """Covariance s²·S⁻¹ of the constants (S the marginal information), 95 % half-widths in
    ``QUANTITIES`` units by the delta method, and the correlation matrix."""
    r = problem.residual(z)
    dof = r.size - z.size
    s2 = float(r @ r) / dof
    names = problem.names
    if not names:
        return {"ci95": {}, "std": {}, "correlation": np.empty((0, 0)), "s2": s2, "dof": dof}
    information = problem.marginal_information(z)
    covariance = s2 * np.linalg.pinv(information)
    sd = np.sqrt(np.diag(covariance))
    t = float(scipy.stats.t.ppf(0.975, dof))
    constants = problem.constants(z[: problem.p])
    std = {}
    for name, s in zip(names, sd):
        value = getattr(constants, name)
        std[name] = float(s) if name == "sensor_offset_mm" else float(value * s)  # θ = ln c: σ_c = c·σ_θ
    return {
        "ci95": {k: t * v for k, v in std.items()},
        "std": std,
        "correlation": covariance / np.outer(sd, sd),
        "s2": s2,
        "dof": dof,
    }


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
