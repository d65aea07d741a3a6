"""The EIMC's K2 and λ searched for on the linearised loop: eq. (17)'s H∞ optimum, and the most
stable re-tuning at a delay.

K2 = K_c(τ_c s + 1)/(τ_f s + 1) (eq. 23, with its derivative filter).  ``optimise_k2`` minimises
eq. (17)'s

    J = sup_ω ‖(W1·S_yd, W2·R_ud)‖₂,   W1 = 1/(2·K_b), W2 = 1/2   (``sim.analysis.hinf_cost``)

over (K_c, τ_c) subject to internal stability; ``most_stable_eimc`` minimises the spectral radius
of the interconnection over (K_c, τ_c, λ).  Both start from eqs. (24)–(25)'s K2 (and the
configured λ) and search on the logarithms with Nelder–Mead.  They serve the report's K2 claim
(§4.1), its delay limits (§6.3) and ``maglev analyze --retune``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize

from maglev.controllers.eimc import EIMC, EIMCDesign
from maglev.sim.analysis import LinearLoop, frequency_grid, frequency_response, hinf_cost, linear_loop
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError

#: eq. (17)'s cost given to a candidate K2 whose loop is not internally stable
UNSTABLE_COST = 1e6


def k2_overrides(kc_A_per_m: float, tau_s: float) -> dict[str, float]:
    """The run settings that give K2 = K_c(τ_c s + 1) directly instead of by eqs. (24)–(25)."""
    return {"controller.k2_kc_A_per_m": kc_A_per_m, "controller.k2_tau_s": tau_s}


def k2_cost(config: RunConfig, kc_A_per_m: float, tau_s: float, gap_mm: float | None = None) -> float:
    """Eq. (17)'s J of ``config``'s EIMC with K2 = (``kc_A_per_m``, ``tau_s``); ``UNSTABLE_COST``
    for a loop that is not internally stable."""
    trial = linear_loop(config.with_overrides(k2_overrides(kc_A_per_m, tau_s)), gap_mm)
    if not trial.stable:
        return UNSTABLE_COST
    system = trial.linear_system()
    omega = frequency_grid(1 / config.rate_hz)
    s_yd, r_ud = frequency_response(system[0, 1], omega), frequency_response(system[1, 1], omega)
    return hinf_cost(s_yd, r_ud, trial.lin.gain_m_per_A)


def optimise_k2(config: RunConfig, gap_mm: float | None = None) -> dict:
    """K2 minimising eq. (17)'s J, subject to internal stability (module docstring).

    Nelder–Mead on (log|K_c|, log τ_c) from eqs. (24)–(25)'s values; an unstable candidate
    costs ``UNSTABLE_COST``.  Returns the optimum and the rule's K2 with their costs.
    """
    _, rule = _eimc_rule(config, gap_mm)

    def cost(x: np.ndarray) -> float:
        return k2_cost(config, -math.exp(x[0]), math.exp(x[1]), gap_mm)

    start = np.array([math.log(-rule.k2_gain), math.log(rule.k2_tau_s)])
    best = scipy.optimize.minimize(
        cost, start, method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 400}
    )
    return {
        "rule": {"kc_A_per_m": rule.k2_gain, "tau_s": rule.k2_tau_s, "hinf_cost": cost(start)},
        "optimum": {"kc_A_per_m": -math.exp(best.x[0]), "tau_s": math.exp(best.x[1]), "hinf_cost": float(best.fun)},
        "iterations": int(best.nit),
        "converged": bool(best.success),
    }


def _eimc_rule(config: RunConfig, gap_mm: float | None) -> tuple[LinearLoop, EIMCDesign]:
    """The loop with K2 from eqs. (24)–(25), and its design: where the K2 searches start."""
    if config.controller != "eimc":
        raise ConfigError(f"controller = {config.controller!r}: K2 belongs to the EIMC")
    loop = linear_loop(config, gap_mm)
    if not isinstance(loop.controller, EIMC):  # "eimc" registered over in this process
        raise ConfigError(
            f"controller = {config.controller!r}: K2 belongs to the EIMC, not a {type(loop.controller).__name__}"
        )
    return loop, loop.controller.design


def most_stable_eimc(config: RunConfig, gap_mm: float | None = None, max_iterations: int = 200) -> dict:
    """Re-tune K2 (K_c, τ_c) and λ to make the loop as stable as possible.

    Minimises the interconnection's spectral radius (Nelder–Mead on the logarithms, from the
    rule's K2 and the configured λ; K0, K1's shape and K3 as designed).  A minimum ≥ 1 means
    no re-tuning of those three found a stable loop: evidence, from a local search, that the
    structure cannot hold the ball at that delay.
    """
    _, rule = _eimc_rule(config, gap_mm)

    def radius(x: np.ndarray) -> float:
        trial = config.with_overrides(
            k2_overrides(-math.exp(x[0]), math.exp(x[1])) | {"controller.lambda_s": math.exp(x[2])}
        )
        return linear_loop(trial, gap_mm).spectral_radius

    start = np.array([math.log(-rule.k2_gain), math.log(rule.k2_tau_s), math.log(config.get("controller.lambda_s"))])
    best = scipy.optimize.minimize(
        radius, start, method="Nelder-Mead", options={"maxiter": max_iterations, "xatol": 1e-3, "fatol": 1e-7}
    )
    return {
        "delay_ms": config.delay_ms,
        "start_spectral_radius": radius(start),
        "spectral_radius": float(best.fun),
        "stable": bool(best.fun < 1.0),
        "kc_A_per_m": -math.exp(best.x[0]),
        "tau_s": math.exp(best.x[1]),
        "lambda_s": math.exp(best.x[2]),
        "iterations": int(best.nit),
    }
