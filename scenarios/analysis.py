"""Linear analysis of the implemented loop: poles, margins, sensitivities, eq. (17)'s H∞ cost.

Everything is computed on the twin's own linearisation at the operating gap and on the
discrete controller exactly as implemented (``controllers.linear``), with python-control.

- Closed-loop poles: the eigenvalues of the whole interconnection (controller, added delay,
  current loop, coil and ball); internally stable when all lie inside the unit circle.
- Margins of the loop broken at the plant input (the current command): L = −C_yu·P, with P
  the current command → gap chain and C_yu the controller's gap → command channel.  The
  plant is open-loop unstable, so the gain margin is a *reduction* margin (< 1): the loop
  goes unstable if its gain drops below gm.  The delay margin is pm/ω_gc.
- Sensitivities (eqs. 15–16), for a current d added at the plant input: S_yd = y/d [m/A] and
  R_ud = u/d (the controller's whole command; for the EIMC with a perfect model eq. 16's u₂
  is its K2 part).
- Eq. (17)'s cost, J = sup_ω ‖(W1·S_yd, W2·R_ud)‖₂, with the weights that encode the paper's
  6 dB bound: W1 = 1/(2·K_b) A/m (|S_yd| may reach twice the plant's static gain K_b) and
  W2 = 1/2 (|R_ud| may reach 2).  J ≤ 1 means both bounds hold at every frequency.  The
  supremum is taken on 4 000 log-spaced frequencies from 0.01 rad/s to Nyquist.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import control
import numpy as np
import scipy.optimize

from controllers.linear import closed_loop, controller_system, plant_chain, spectral_radius
from scenarios.build import build_controller, build_current_loop, plant_linearization
from scenarios.config import RunConfig
from scenarios.runner import nominal_plant

SIX_DB = 2.0  # 6 dB, as a ratio


@dataclass
class Analysis:
    """The linear analysis of one configuration (SI units, frequencies in rad/s)."""

    controller: str
    gap_mm: float
    poles: np.ndarray = field(repr=False)
    internally_stable: bool
    spectral_radius: float
    gain_margin: float
    phase_margin_deg: float
    gain_crossover_rad_s: float
    phase_crossover_rad_s: float
    delay_margin_ms: float
    stability_margin: float
    s_yd_peak_m_per_A: float
    s_yd_peak_db: float  # relative to the plant's static gain K_b
    r_ud_peak: float
    r_ud_peak_db: float
    hinf_cost: float
    omega_rad_s: np.ndarray = field(repr=False)
    loop: np.ndarray = field(repr=False)
    s_yd: np.ndarray = field(repr=False)
    r_ud: np.ndarray = field(repr=False)

    def summary(self) -> dict:
        """The scalar results, JSON-ready (None where undefined)."""
        out = {}
        for key, value in asdict(self).items():
            if isinstance(value, np.ndarray) or key.startswith("_"):
                continue
            if isinstance(value, float) and not math.isfinite(value):
                value = None
            out[key] = value
        out["closed_loop_poles"] = [[float(p.real), float(p.imag)] for p in self.poles]
        out["six_db_bound"] = {"S_yd": self.s_yd_peak_db <= 6.0, "R_ud": self.r_ud_peak_db <= 6.0}
        out["weights"] = {"W1_A_per_m": 1 / (SIX_DB * self._kb), "W2": 1 / SIX_DB}
        return out

    _kb: float = field(default=math.nan, repr=False)


def _frequencies(dt: float) -> np.ndarray:
    return np.logspace(-2, np.log10(math.pi / dt * 0.999), 4000)


def _response(system, omega: np.ndarray) -> np.ndarray:
    return np.asarray(control.frequency_response(system, omega).complex).reshape(-1)


def hinf_cost(s_yd: np.ndarray, r_ud: np.ndarray, kb: float) -> float:
    """J = sup ‖(W1·S_yd, W2·R_ud)‖₂ with W1 = 1/(2·K_b), W2 = 1/2 (eq. 17's weights, module doc)."""
    return float(np.max(np.hypot(np.abs(s_yd) / (SIX_DB * kb), np.abs(r_ud) / SIX_DB)))


def loop_margins(loop) -> dict[str, float]:
    """Gain, phase, stability and delay margins of a loop transfer L (negative feedback).

    python-control's ``stability_margins``; the delay margin is pm [rad]/ω_gc, the extra
    delay that turns the phase margin to zero at the gain crossover.
    """
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # python-control's note on its 'frd' fallback
        gm, pm, sm, wpc, wgc, _ = control.stability_margins(loop)
    ok = math.isfinite(pm) and math.isfinite(wgc) and wgc > 0
    return {"gain_margin": float(gm), "phase_margin_deg": float(pm), "stability_margin": float(sm),
            "phase_crossover_rad_s": float(wpc), "gain_crossover_rad_s": float(wgc),
            "delay_margin_s": math.radians(pm) / wgc if ok else math.nan}


@dataclass(frozen=True)
class LinearLoop:
    """``config``'s loop, linearised: the controller as implemented (designed on the nominal
    model), the current loop, the twin's linearisation at the gap, and the interconnection."""

    config: RunConfig
    gap_mm: float
    controller: object
    current_loop: object
    lin: object
    system: object

    @property
    def spectral_radius(self) -> float:
        return spectral_radius(self.system)


def linear_loop(config: RunConfig, gap_mm: float | None = None) -> LinearLoop:
    """The linear closed loop of ``config`` at ``gap_mm`` (default: the set-point)."""
    gap_mm = config.setpoint_mm if gap_mm is None else gap_mm
    if not (0 < gap_mm <= 14):
        raise ValueError(f"gap_mm = {gap_mm!r}: must be in (0, 14] mm, the ball's travel")
    plant = nominal_plant(config.rate_hz)
    controller = build_controller(config.controller_settings(), plant)
    current_loop = build_current_loop(plant, config.rate_hz)
    lin = plant_linearization(plant, gap_mm * 1e-3)
    system = closed_loop(controller, current_loop, lin.A, lin.B, command_delay_samples=config.delay_samples)
    return LinearLoop(config, gap_mm, controller, current_loop, lin, system)


def analyze(config: RunConfig, gap_mm: float | None = None) -> Analysis:
    """Analyse ``config``'s controller on the nominal twin linearised at ``gap_mm``
    (default: the set-point)."""
    linear = linear_loop(config, gap_mm)
    controller, current_loop, lin, system = linear.controller, linear.current_loop, linear.lin, linear.system
    dt = controller.dt
    poles = np.linalg.eigvals(np.asarray(system.A))
    radius = float(np.max(np.abs(poles)))
    chain = plant_chain(current_loop, lin.A, lin.B, config.delay_samples)
    loop = -(controller_system(controller)[0, 1] * chain)
    margins = loop_margins(loop)
    gm, pm, sm, wpc, wgc = (margins[k] for k in ("gain_margin", "phase_margin_deg", "stability_margin",
                                                 "phase_crossover_rad_s", "gain_crossover_rad_s"))
    delay_margin = margins["delay_margin_s"] * 1e3
    omega = _frequencies(dt)
    s_yd, r_ud = _response(system[0, 1], omega), _response(system[1, 1], omega)
    kb = lin.gain_m_per_A
    analysis = Analysis(
        controller=config.controller, gap_mm=linear.gap_mm, poles=poles, internally_stable=radius < 1.0, spectral_radius=radius,
        gain_margin=float(gm), phase_margin_deg=float(pm), gain_crossover_rad_s=float(wgc),
        phase_crossover_rad_s=float(wpc), delay_margin_ms=delay_margin, stability_margin=float(sm),
        s_yd_peak_m_per_A=float(np.max(np.abs(s_yd))),
        s_yd_peak_db=float(20 * np.log10(np.max(np.abs(s_yd)) / kb)),
        r_ud_peak=float(np.max(np.abs(r_ud))), r_ud_peak_db=float(20 * np.log10(np.max(np.abs(r_ud)))),
        hinf_cost=hinf_cost(s_yd, r_ud, kb), omega_rad_s=omega, loop=_response(loop, omega), s_yd=s_yd, r_ud=r_ud,
    )
    analysis._kb = kb
    return analysis


def optimise_k2(config: RunConfig, gap_mm: float | None = None) -> dict:
    """K2 = K_c(τ_c s + 1)/(τ_f s + 1) minimising eq. (17)'s J, subject to internal stability.

    Nelder–Mead on (log|K_c|, log τ_c) from eqs. (24)–(25)'s values; an unstable candidate
    costs 1e6.  Returns the optimum and the rule's K2 with their costs.
    """
    start_loop = _eimc_rule(config, gap_mm)
    rule = start_loop.controller.design
    omega = _frequencies(1 / config.rate_hz)
    kb = start_loop.lin.gain_m_per_A

    def cost(x: np.ndarray) -> float:
        trial = linear_loop(config.with_overrides({"k2_kc_A_per_m": -math.exp(x[0]), "k2_tau_s": math.exp(x[1])}),
                            gap_mm)
        if trial.spectral_radius >= 1.0:
            return 1e6
        return hinf_cost(_response(trial.system[0, 1], omega), _response(trial.system[1, 1], omega), kb)

    start = np.array([math.log(-rule.k2_gain), math.log(rule.k2_tau_s)])
    best = scipy.optimize.minimize(cost, start, method="Nelder-Mead",
                                   options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 400})
    return {"rule": {"kc_A_per_m": rule.k2_gain, "tau_s": rule.k2_tau_s, "hinf_cost": cost(start)},
            "optimum": {"kc_A_per_m": -math.exp(best.x[0]), "tau_s": math.exp(best.x[1]),
                        "hinf_cost": float(best.fun)},
            "iterations": int(best.nit), "converged": bool(best.success)}


def _eimc_rule(config: RunConfig, gap_mm: float | None) -> LinearLoop:
    """The loop with K2 from eqs. (24)–(25): where the K2 searches start."""
    if config.controller != "eimc":
        raise ValueError(f"controller = {config.controller!r}: K2 belongs to the EIMC")
    return linear_loop(config, gap_mm)


def figures(analysis: Analysis):
    """(Bode of the loop, |S_yd| and |R_ud| against the 6 dB bound) as matplotlib figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = analysis.omega_rad_s
    bode, (ax_mag, ax_phase) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax_mag.semilogx(w, 20 * np.log10(np.abs(analysis.loop)))
    ax_mag.axhline(0, color="k", lw=0.6)
    ax_mag.set_ylabel("|L| [dB]")
    ax_mag.set_title(f"{analysis.controller.upper()} loop broken at the plant input, {analysis.gap_mm:g} mm: "
                     f"PM {analysis.phase_margin_deg:.1f}°, delay margin {analysis.delay_margin_ms:.1f} ms")
    ax_phase.semilogx(w, np.degrees(np.unwrap(np.angle(analysis.loop))))
    ax_phase.set_ylabel("∠L [deg]")
    ax_phase.set_xlabel("frequency ω [rad/s]")
    for ax in (ax_mag, ax_phase):
        ax.grid(True, which="both", alpha=0.3)
    bode.tight_layout()

    sens, ax = plt.subplots(figsize=(8, 4.5))
    ax.semilogx(w, 20 * np.log10(np.abs(analysis.s_yd) / analysis._kb), label="|S_yd|/K_b (eq. 15)")
    ax.semilogx(w, 20 * np.log10(np.abs(analysis.r_ud)), label="|R_ud| (eq. 16)")
    ax.axhline(6.0, color="r", ls="--", lw=1, label="6 dB bound")
    ax.set_xlabel("frequency ω [rad/s]")
    ax.set_ylabel("magnitude [dB]")
    ax.set_title(f"Disturbance sensitivities, {analysis.controller.upper()} at {analysis.gap_mm:g} mm "
                 f"(H∞ cost of eq. 17: {analysis.hinf_cost:.3f})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    sens.tight_layout()
    return bode, sens


def most_stable_eimc(config: RunConfig, gap_mm: float | None = None, max_iterations: int = 200) -> dict:
    """Re-tune K2 (K_c, τ_c) and λ to make the loop as stable as possible.

    Minimises the interconnection's spectral radius (Nelder–Mead on the logarithms, from the
    rule's K2 and the configured λ; K0, K1's shape and K3 as designed).  A minimum ≥ 1 means
    no re-tuning of those three found a stable loop: evidence, from a local search, that the
    structure cannot hold the ball at that delay.
    """
    rule = _eimc_rule(config, gap_mm).controller.design

    def radius(x: np.ndarray) -> float:
        trial = config.with_overrides({"k2_kc_A_per_m": -math.exp(x[0]), "k2_tau_s": math.exp(x[1]),
                                       "lambda_s": math.exp(x[2])})
        return linear_loop(trial, gap_mm).spectral_radius

    start = np.array([math.log(-rule.k2_gain), math.log(rule.k2_tau_s), math.log(config.lambda_s)])
    best = scipy.optimize.minimize(radius, start, method="Nelder-Mead",
                                   options={"maxiter": max_iterations, "xatol": 1e-3, "fatol": 1e-7})
    return {"delay_ms": config.delay_ms, "start_spectral_radius": radius(start),
            "spectral_radius": float(best.fun), "stable": bool(best.fun < 1.0),
            "kc_A_per_m": -math.exp(best.x[0]), "tau_s": math.exp(best.x[1]), "lambda_s": math.exp(best.x[2]),
            "iterations": int(best.nit)}
