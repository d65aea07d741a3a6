"""Linear analysis: margins against a textbook loop, poles against eq. (10), K2 by H∞."""

import math

import control
import numpy as np
import pytest

from maglev.controllers.base import overshoot_damping
from maglev.controllers.eimc import EIMC, design_eimc, model_from_linearization
from maglev.controllers.linear import controller_system
from maglev.scenarios.eimc_tuning import k2_cost, k2_overrides, optimise_k2
from maglev.sim.analysis import analyze, frequency_grid, loop_margins, sampled_margins
from maglev.sim.build import design_plant
from maglev.sim.config import RunConfig


@pytest.mark.parametrize("dt", [None, 1e-3])
def test_margins_of_a_textbook_loop(dt):
    """L = 1/(s(s+1)(s+2)): GM = 6 at √2 rad/s, PM = 53.4° at 0.446 rad/s, delay margin 2.09 s."""
    loop = control.tf([1], [1, 3, 2, 0])
    if dt:
        loop = control.sample_system(loop, dt, "zoh")
    m = loop_margins(loop)
    assert m["gain_margin"] == pytest.approx(6.0, rel=2e-3)
    assert m["phase_crossover_rad_s"] == pytest.approx(math.sqrt(2), rel=2e-3)
    assert m["phase_margin_deg"] == pytest.approx(53.41, abs=0.05)
    assert m["gain_crossover_rad_s"] == pytest.approx(0.4457, rel=1e-3)
    assert m["delay_margin_s"] == pytest.approx(math.radians(53.41) / 0.4457, rel=2e-3)


@pytest.mark.parametrize("dt", [None, 1e-3])
def test_margins_read_off_a_sampled_response_match_the_textbook_loops(dt):
    """The sampled response's margins (identified loops, spurious crossovers) on two loops whose
    margins are known in closed form: L = 1/(s(s+1)(s+2)) (above), and L = 2/(s − 1), an
    open-loop unstable plant under proportional feedback: L(0) = −2, so the reduction margin
    1/2 is at ω = 0 (no crossing of the negative real axis elsewhere), |L| = 1 at √3 rad/s where
    ∠L = −120° (PM 60°), and 1 + L = (s + 1)/(s − 1) has |1 + L| = 1 at every ω (disk margin 1)."""
    textbook = control.tf([1], [1, 3, 2, 0])
    unstable = control.tf([2], [1, -1])
    if dt:
        textbook, unstable = (control.sample_system(loop, dt, "zoh") for loop in (textbook, unstable))
    omega = frequency_grid(dt or 1e-4)
    m = sampled_margins(control.frequency_response(textbook, omega).complex, omega)
    assert m["gain_margin"] == pytest.approx(6.0, rel=2e-3)
    assert m["phase_margin_deg"] == pytest.approx(53.41, abs=0.05)
    assert m["delay_margin_s"] == pytest.approx(math.radians(53.41) / 0.4457, rel=2e-3)
    omega = np.concatenate([[0.0], omega])
    response = control.frequency_response(unstable, omega).complex
    m = sampled_margins(response, omega)
    assert m["gain_margin"] == pytest.approx(0.5, rel=1e-9) and m["phase_crossover_rad_s"] == 0.0
    assert m["phase_margin_deg"] == pytest.approx(60.0, abs=0.1)
    assert m["gain_crossover_rad_s"] == pytest.approx(math.sqrt(3), rel=2e-3)
    assert m["stability_margin"] == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize("controller", ["eimc", "piv", "lqr", "mpc"])
def test_each_built_ins_margins_are_consistent_with_its_nyquist_plot(controller):
    """Geometry of the Nyquist plot: the disk margin min|1 + L| is at most |1 + L| at the gain
    crossover, 2·sin(PM/2), and at the phase crossover, |1/GM − 1|; every margin is found (an
    open-loop unstable plant has a reduction margin, GM < 1)."""
    a = analyze(RunConfig().with_overrides({"controller": controller}))
    assert 0 < a.gain_margin < 1 and 0 < a.phase_margin_deg < 90
    assert a.stability_margin <= 2 * math.sin(math.radians(a.phase_margin_deg) / 2) + 1e-6
    assert a.stability_margin <= abs(1 / a.gain_margin - 1) + 1e-6


def _continuous_eimc_poles(design, ball):
    """The eq. (10) loop in continuous time (θ = 0, G = ball): the roots of its denominator."""
    blocks = [
        control.tf(*_nd(design.k1()), inputs="k1_in", outputs="v", name="K1"),
        control.tf(*_nd(design.g_star()), inputs="u_m", outputs="y_m", name="Gs"),
        control.tf(*_nd(design.k0()), inputs="y_m", outputs="k0_out", name="K0"),
        control.tf(*_nd(design.k2()), inputs="e", outputs="k2_out", name="K2"),
        control.tf(*_nd(design.k3()), inputs="y", outputs="k3_out", name="K3"),
        control.tf(*_nd(ball), inputs="u", outputs="y", name="G"),
        control.summing_junction(["y", "-y_m"], "e", name="e_sum"),
        control.summing_junction(["r", "-e"], "k1_in", name="k1_sum"),
        control.summing_junction(["v", "-k0_out"], "u_m", name="um_sum"),
        control.summing_junction(["u_m", "-k2_out", "-k3_out"], "u", name="u_sum"),
    ]
    loop = control.interconnect(blocks, inplist=["r"], outlist=["y"], inputs=["r"], outputs=["y"])
    return np.linalg.eigvals(np.asarray(loop.A))


def _nd(tf):
    return tf.num[0][0], tf.den[0][0]


def test_implemented_eimc_poles_are_the_roots_of_eq_10s_denominator():
    """The discrete loop (implemented EIMC, ZOH-sampled linear ball, θ = 0) against the
    continuous eq. (10) loop: every pole with |s|·T < 0.06 matches within 3 %.  Faster poles
    move more (−85 rad/s becomes −95 rad/s): the ZOH's half-sample delay and Tustin's warping
    grow with |s|·T."""
    dt = 1e-3
    lin = design_plant(1000.0).linearization(0.006)
    model = model_from_linearization(lin)
    design = design_eimc(**model, theta_s=0.0, k2_theta_s=0.010, lambda_s=0.2)
    ball = control.tf(lin.current_to_gap_num, lin.current_to_gap_den)
    cont = _continuous_eimc_poles(design, ball)
    controller = EIMC(design, dt, 0.0, 0.0)
    plant = control.sample_system(control.ss(ball), dt, "zoh", inputs=["u"], outputs=["y_p"])
    # r = 0: y = P·u and u = C_yu·y, a positive-feedback loop of P·C_yu
    closed = control.feedback(plant * controller_system(controller)[0, 1], 1, sign=+1)
    disc = np.log(np.linalg.eigvals(np.asarray(closed.A)).astype(complex)) / dt
    slow = [p for p in cont if abs(p) * dt < 0.06]  # where one sample's ZOH/Tustin error is small
    assert len(slow) >= 3  # 1/λ's mode, the model's −1/τ₂ and K2's loop: the dominant dynamics
    for pole in slow:
        nearest = disc[np.argmin(np.abs(disc - pole))]
        assert abs(nearest - pole) < 0.03 * abs(pole) + 0.05, (pole, nearest)


def test_piv_dominant_poles_are_the_designed_pair():
    """At its 6 mm design gap, the implemented PIV (with the current loop and the 75 Hz
    velocity filter the design ignores) keeps the designed pair within 15 % in ω_n and ζ.
    The third designed pole, p₀ = 30 rad/s, moves: the current loop's lag acts on it."""
    a = analyze(RunConfig(controller="piv"), gap_mm=6.0)
    s = np.log(a.poles.astype(complex)) * 1000.0
    pair = max((p for p in s if p.imag > 1), key=lambda p: p.real)
    zeta = overshoot_damping(0.05)
    omega = 4 / (zeta * 0.3)
    assert abs(pair) == pytest.approx(omega, rel=0.15)
    assert -pair.real / abs(pair) == pytest.approx(zeta, rel=0.15)


@pytest.mark.parametrize("controller", ["eimc", "piv"])
def test_analysis_agrees_with_the_delay_sweep(controller):
    """The delay margin predicts the largest stable added delay to within one 1 ms sample."""
    from maglev.scenarios.delay import max_stable_delay_ms

    config = RunConfig(controller=controller)
    margin = analyze(config).delay_margin_ms
    assert abs(max_stable_delay_ms(config) - margin) <= 1.0 + 1e-9


@pytest.fixture(scope="module")
def k2():
    return optimise_k2(RunConfig())


def test_optimised_k2_is_a_stable_local_minimum_of_eq_17(k2):
    """The search's optimum is what eq. (17) asks for, checked apart from the search:

    - its loop is internally stable and ``maglev analyze`` finds the same J;
    - J is at least 1/2, the bound no controller with integral action can beat: a constant
      current d at the plant input is cancelled in the steady state, so R_ud(0) = −1
      (eq. 16) and W2·|R_ud(0)| = 1/2;
    - no step of ±5 % in K_c or τ_c alone lowers J (a local minimum, not a point where the
      search gave up)."""
    best = k2["optimum"]
    a = analyze(RunConfig().with_overrides(k2_overrides(best["kc_A_per_m"], best["tau_s"])))
    assert a.internally_stable
    assert a.hinf_cost == pytest.approx(best["hinf_cost"], rel=1e-9)
    assert a.r_ud[0] == pytest.approx(-1.0, abs=0.01)  # at 0.01 rad/s: the DC cancellation
    assert best["hinf_cost"] >= 0.5
    for kc, tau in [(1.05, 1), (1 / 1.05, 1), (1, 1.05), (1, 1 / 1.05)]:
        nearby = k2_cost(RunConfig(), best["kc_A_per_m"] * kc, best["tau_s"] * tau)
        assert nearby >= best["hinf_cost"] - 1e-6, (kc, tau)


def test_stability_search_never_worsens_its_start():
    from maglev.scenarios.eimc_tuning import most_stable_eimc

    result = most_stable_eimc(RunConfig(delay_ms=30.0), max_iterations=15)
    assert result["spectral_radius"] <= result["start_spectral_radius"] + 1e-12
    assert result["start_spectral_radius"] > 1.0  # eq. (35)'s K2 at 30 ms: unstable, as the delay scenario finds
    assert result["kc_A_per_m"] < 0 and result["tau_s"] > 0 and result["lambda_s"] > 0
