"""EIMC: the design against eqs. (33)–(36), and eq. (10) against the implementation."""

import math

import control
import numpy as np
import pytest

from maglev import twin
from maglev.controllers.blocks import DelayLine, DiscreteTF
from maglev.controllers.eimc import EIMC, design_eimc, eq10, model_from_linearization
from maglev.twin.linearize import linearize

DT = 1e-3


@pytest.fixture(scope="module")
def lin6():
    return linearize(twin.Plant(), 0.006)


@pytest.fixture(scope="module")
def model(lin6):
    return model_from_linearization(lin6)


def test_model_from_the_twin_is_eq_32(model):
    assert model["K"] == pytest.approx(-0.007, rel=1e-2)
    assert model["tau1_s"] == pytest.approx(0.0175, rel=1e-2)
    assert model["tau2_s"] == pytest.approx(0.0175, rel=1e-2)


def test_gains_reproduce_eqs_33_to_36(model):
    d = design_eimc(**model, theta_s=0.010, lambda_s=0.2)
    assert d.k0_gain == pytest.approx(-285.92, rel=5e-3)
    assert d.tau1_s == pytest.approx(0.0175, rel=5e-3)  # eq. (33)'s "0.175" is τ₁
    assert d.k1_gain == pytest.approx(-1 / 0.007, rel=5e-3)
    assert d.lambda_s == 0.2
    assert d.k2_gain == pytest.approx(-239.92, rel=5e-3)  # eq. (35), from θ = 10 ms
    assert d.k2_tau_s == pytest.approx(0.0215, rel=5e-3)
    assert d.k3_gain == -1.3
    assert d.k3_omega_rad_s**2 == pytest.approx(222066, rel=5e-3)
    assert 2 * d.k3_zeta * d.k3_omega_rad_s == pytest.approx(848.23, rel=5e-3)


def test_k0_makes_the_model_stable_as_eq_21_states(model):
    """With the unfiltered K0 = (2/K)(τ₁s + 1), P* = K/((τ₁s + 1)(τ₂s + 1))."""
    d = design_eimc(**model, theta_s=0.001)
    k0 = control.tf([d.k0_gain * d.tau1_s, d.k0_gain], [1.0])
    p_star = control.minreal(control.feedback(d.g_star(), k0), verbose=False)
    np.testing.assert_allclose(np.sort(p_star.poles().real), [-1 / d.tau2_s, -1 / d.tau1_s], rtol=1e-6)
    assert p_star.dcgain() == pytest.approx(d.K, rel=1e-9)
    # and the filtered K0 the implementation uses keeps P* stable
    assert np.all(d.p_star().poles().real < 0)


@pytest.mark.parametrize("theta_ms, branch", [(5.0, "≤ 0.7"), (20.0, "0.7–1.5")])
def test_k2_rule_on_both_branches_of_eq_24(model, theta_ms, branch):
    d = design_eimc(**model, theta_s=0.001, k2_theta_s=theta_ms * 1e-3)
    ratio = theta_ms * 1e-3 / d.tau1_s
    coeffs = (0.53, 0.75) if ratio <= 0.7 else (0.51, 0.683)
    assert d.k2_gain == pytest.approx((coeffs[0] / ratio + coeffs[1]) / d.K, rel=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"k2_theta_s": 0.030}, "1.5"),  # θ/τ₁ = 1.7: outside eq. (24)
        ({"k2_theta_s": 0.0}, "1.5"),
        ({"K": 0.007}, "negative"),
        ({"K": 0.0}, "negative"),
        ({"tau1_s": 0.0}, "tau1_s"),
        ({"tau2_s": -0.01}, "tau2_s"),
        ({"lambda_s": 0.0}, "lambda_s"),
        ({"theta_s": -0.001}, "theta_s"),
    ],
)
def test_invalid_designs_raise_naming_the_problem(model, kwargs, match):
    args = dict(model, theta_s=0.001) | kwargs
    with pytest.raises(ValueError, match=match):
        design_eimc(**args)


def test_model_delay_rounds_to_the_nearest_sample(model):
    for theta, rate, n in ((0.001, 1000, 1), (0.001, 500, 1), (0.0004, 1000, 0), (0.0105, 1000, 11), (0.011, 500, 6)):
        d = design_eimc(**model, theta_s=theta, k2_theta_s=0.01)
        assert EIMC(d, 1 / rate, 0.006, 0.8576).delay_n == n


def _closed_loop_impulse(controller, lin, which, n=2**15, amp=1e-6):
    """Impulse response of the implemented controller on the ZOH-sampled linear ball, with the
    plant delay equal to the model's (a perfect model).  Returns ω and the frequency response."""
    controller.reset()
    plant = DiscreteTF(lin.current_to_gap_num, lin.current_to_gap_den, controller.dt, "zoh")
    delay = DelayLine(controller.delay_n)  # G = G*·e^(−θs): d enters before the delay, as in eq. (10)
    ys = np.zeros(n)
    for k in range(n):
        y = plant.peek()
        r = amp if (which == "r" and k == 0) else 0.0
        d = amp if (which == "d" and k == 0) else 0.0
        u = controller.step(k * controller.dt, r, y)
        plant.step(delay.step(u + d))
        ys[k] = y
    return 2 * np.pi * np.fft.rfftfreq(n, controller.dt), np.fft.rfft(ys) / amp


@pytest.mark.parametrize("lam", [0.17, 0.2])
def test_eq_10_holds_for_the_implementation(lin6, model, lam):
    """r→y and d→y of the implemented discrete EIMC on the linearised twin match eq. (10)
    within 2 % up to 50 rad/s.  Discretisation accounted for: the ZOH delays the sampled
    plant and the sampled model G* by T/2; the model delay is n·T."""
    design = design_eimc(**model, theta_s=0.001, k2_theta_s=0.010, lambda_s=lam)
    controller = EIMC(design, DT, 0.0, 0.0)
    theta = controller.delay_n * DT
    ball = control.tf(lin6.current_to_gap_num, lin6.current_to_gap_den)
    zoh_model = lambda s: design.g_star()(s) * np.exp(-s * DT / 2)  # noqa: E731
    plant = lambda s: ball(s) * np.exp(-s * (theta + DT / 2))  # noqa: E731
    for which, index in (("r", 0), ("d", 1)):
        omega, response = _closed_loop_impulse(controller, lin6, which)
        band = (omega > 0) & (omega <= 50)
        expected = eq10(design, plant, 1j * omega[band], model_delay_s=theta, model=zoh_model)[index]
        error = np.abs(response[band] - expected) / np.abs(expected)
        assert error.max() < 0.02, f"{which}→y differs from eq. (10) by {error.max():.2%}"


def test_perfect_model_tracking_is_p_k1_eq_14_only_without_k3(model):
    """With G = G*e^(−θs) and K3 = 0, eq. (10) reduces to y/r = P*·K1·e^(−θs) (eq. 14) for any K2.
    With the paper's K3 it does not: K3 feeds back y itself, so the text's claim after eq. (10)
    that K3 "comes into act only during model mismatch" is wrong."""
    s = 1j * np.linspace(0.1, 50, 50)
    for k2_theta in (0.005, 0.010, 0.020):
        design = design_eimc(**model, theta_s=0.001, k2_theta_s=k2_theta, kp=0.0)
        plant = lambda s, d=design: d.g_star()(s) * np.exp(-0.001 * s)  # noqa: E731
        t_ry, _ = eq10(design, plant, s)
        expected = design.p_star()(s) * design.k1()(s) * np.exp(-0.001 * s)
        np.testing.assert_allclose(t_ry, expected, rtol=1e-9)
    paper = design_eimc(**model, theta_s=0.001, k2_theta_s=0.010)
    t_ry, _ = eq10(paper, lambda s: paper.g_star()(s) * np.exp(-0.001 * s), s)
    expected = paper.p_star()(s) * paper.k1()(s) * np.exp(-0.001 * s)
    assert np.max(np.abs(t_ry - expected) / np.abs(expected)) > 0.01


def test_no_offset_at_dc_even_with_a_mismatched_plant(model):
    """IMC's integral action: eq. (10)'s r→y is 1 at s → 0 for any plant gain."""
    design = design_eimc(**model, theta_s=0.001, k2_theta_s=0.010)
    for gain in (0.5, 1.0, 2.0):
        plant = lambda s, g=gain: g * design.g_star()(s)  # noqa: E731
        t_ry, _ = eq10(design, plant, np.array([1e-6j]))
        assert abs(t_ry[0]) == pytest.approx(1.0, abs=1e-4)


def test_bumpless_reset_starts_at_rest_on_the_post(model):
    """At rest at 14 mm the command is the linear model's equilibrium current there,
    I_c0 + Δx/K_b, and it stays there while nothing moves."""
    design = design_eimc(**model, theta_s=0.001, k2_theta_s=0.010)
    i0 = 0.8576
    c = EIMC(design, DT, 0.006, i0)
    c.reset(0.014)
    commands = [c.step(k * DT, 0.014, 0.014) for k in range(200)]
    expected = i0 + 0.008 / abs(design.K)
    assert commands == pytest.approx([expected] * 200, rel=1e-9)
    assert math.isfinite(commands[-1])
