"""Quanser's time-domain specifications, and what each step of realism does to them.

Both of Quanser's loops are designed by placing closed-loop poles from an overshoot and a
peak or settling time, which holds for the poles alone.  Each loop also has zeros, and the
twin adds what the design leaves out.  For each loop the step response's overshoot and peak
(or settling) time are computed, in this order:

1. the designed poles alone (the specification, by construction);
2. the continuous loop with its zeros: the PI's zero at −K_i/K_p; for PIV, the zeros that
   K_ff·r + K_p·e + K_i∫e put in r → x_b, with an ideal current source (I = I_cmd);
3. the loop as implemented and linearised on the twin: discrete at the control rate, the
   ZOH-sampled coil and ball, the current loop inside the position loop (``sim.linear``);
   for the position loop also with the reference slew-limited to 5 mm/s.

The nonlinear twin's own steps (``scenarios/step.py``, ``scenarios/current_step.py``) are then
compared with item 3, all by the same edge metrics (``scenarios.metrics.edge_response``).  The
specifications themselves, and where they come from, are in ``docs/plant.md``.
"""

from __future__ import annotations

import math

import numpy as np

from maglev.scenarios.metrics import edge_response


def _step(system, duration_s: float, dt: float | None = None) -> dict:
    import control

    t = np.arange(0.0, duration_s, dt or 1e-4)
    T, y = control.step_response(system, T=t)
    return edge_response(np.asarray(T), np.squeeze(y), 0.0, 1.0, 0.0)


def _poles_only(poles: list[complex], duration_s: float) -> dict:
    import control

    den = np.real(np.poly(poles))
    return _step(control.tf([den[-1]], den), duration_s)


def current_loop_steps(plant, duration_s: float = 0.2) -> dict:
    """The PI current loop on the coil G_c = K_c/(τ_c·s + 1): the spec, with the PI's zero, and
    discrete at ``plant.dt`` (forward-Euler integral, ZOH coil) — all linear (no ±24 V rail)."""
    import control

    design, params = plant.current_loop().design, plant.params
    coil = control.tf([1 / params.resistance_ohm], [params.coil_time_constant_s, 1])
    pi = control.tf([design.kp_V_per_A, design.ki_V_per_A_s], [1, 0])
    w, z = design.omega_n_rad_s, design.zeta
    pair = [complex(-z * w, w * math.sqrt(1 - z * z)), complex(-z * w, -w * math.sqrt(1 - z * z))]
    discrete = control.feedback(
        plant.current_loop().linear_system()[0, 0] * control.sample_system(coil, plant.dt, "zoh")
    )
    return {
        "spec": {"overshoot_pct": design.overshoot * 100, "peak_time_s": design.peak_time_s},
        "poles_only": _poles_only(pair, duration_s),
        "continuous_with_zero": _step(control.feedback(pi * coil), duration_s),
        "discrete_linear": _step(discrete, duration_s, plant.dt),
    }


def piv_steps(config, edge_mm: float, duration_s: float = 1.5) -> dict:
    """Quanser's PIV at ``config``'s set-point: the spec, its poles alone, the continuous loop
    with its zeros and an ideal current source, and the linearised twin (raw and slew-limited
    edges of ``edge_mm``: the slew limit's effect depends on the edge's size)."""
    import control

    from maglev.controllers.piv import PIV
    from maglev.sim.analysis import linear_loop
    from maglev.sim.build import build_controller, run_design_plant
    from maglev.sim.errors import ConfigError

    plant = run_design_plant(config)
    piv = build_controller(config, plant)
    if not isinstance(piv, PIV):
        raise ConfigError(f"controller = {config.controller!r}: Quanser's specification is the PIV's")
    d = piv.design
    gap = config.setpoint_mm * 1e-3
    w_b = plant.params.ball_pole_rad_s(gap)
    zeta, w = designed_pair(d)
    pair = [complex(-zeta * w, w * math.sqrt(1 - zeta**2)), complex(-zeta * w, -w * math.sqrt(1 - zeta**2))]
    # x_b/I = −K_b·ω_b²/(s² − ω_b²); I = K_ff·r + (K_p + K_i/s)·(r − x) − K_v·s·x (the design's ideal derivative)
    ball = control.tf([-plant.params.gain_m_per_A * w_b**2], [1, 0, -(w_b**2)])
    forward = control.tf([d.kff_A_per_m + d.kp_A_per_m, d.ki_A_per_m_s], [1, 0])  # acts on r (K_ff + PI)
    feedback = control.tf([d.kv_A_s_per_m, d.kp_A_per_m, d.ki_A_per_m_s], [1, 0])  # acts on x (K_v·s + PI)
    continuous = ball * forward / (1 + ball * feedback)
    loop = linear_loop(config).linear_system()
    linear = loop[0, 0]
    poles = np.log(np.linalg.eigvals(np.asarray(loop.A)).astype(complex)) / plant.dt
    raw = _linear_edge(linear, edge_mm * 1e-3, duration_s, None)
    ramp = _linear_edge(linear, edge_mm * 1e-3, duration_s, config.slew_mm_s * 1e-3)
    return {
        "spec": {"overshoot_pct": d.overshoot * 100, "settling_time_s": d.settling_time_s, "p0_rad_s": d.p0_rad_s},
        "poles_only": _poles_only(pair + [-d.p0_rad_s], duration_s),
        "continuous_with_zeros": _step(control.minreal(continuous, verbose=False), duration_s),
        "discrete_linear": raw,
        "discrete_linear_slew_limited": ramp,
        "linear_poles": _dominant(poles, d.p0_rad_s),
    }


def _dominant(poles_rad_s: np.ndarray, p0_rad_s: float) -> dict:
    """The linearised loop's dominant complex pair (ω_n, ζ) and the real pole nearest −p₀, which
    the design placed at −p₀ and the current loop's lag moves [rad/s]."""
    pair = max((p for p in poles_rad_s if p.imag > 1), key=lambda p: p.real)
    real = [p.real for p in poles_rad_s if abs(p.imag) < 1e-6 and p.real < -1]
    third = min(real, key=lambda r: abs(r + p0_rad_s))
    return {
        "pair_omega_n_rad_s": float(abs(pair)),
        "pair_zeta": float(-pair.real / abs(pair)),
        "third_pole_rad_s": float(third),
    }


def designed_pair(design) -> tuple[float, float]:
    """ζ and ω of the designed complex pair (``controllers/piv.py``)."""
    from maglev.controllers.base import overshoot_damping

    zeta = overshoot_damping(design.overshoot)
    return zeta, 4 / (zeta * design.settling_time_s)


def linear_edge(config, edge_mm: float, slew_limited: bool, duration_s: float = 1.5) -> dict:
    """The edge metrics ``config``'s linearised loop (at its set-point) predicts for a reference
    edge of ``edge_mm`` (> 0: down), raw or slew-limited at ``config.slew_mm_s``."""
    from maglev.sim.analysis import linear_loop

    system = linear_loop(config).linear_system()[0, 0]
    return _linear_edge(system, edge_mm * 1e-3, duration_s, config.slew_mm_s * 1e-3 if slew_limited else None)


def _linear_edge(system, step_m: float, duration_s: float, slew_m_s: float | None) -> dict:
    """The linear r → y response to one edge of ``step_m`` (slew-limited at ``slew_m_s``)."""
    import control

    dt = float(system.dt)
    t = np.arange(0.0, duration_s, dt)
    r = np.full(t.size, step_m) if slew_m_s is None else np.minimum(t * slew_m_s, step_m)
    y = np.squeeze(control.forced_response(system, T=t, U=r).outputs)
    return edge_response(t, y, 0.0, step_m, 0.0)
