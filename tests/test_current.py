import math

import pytest

from maglev import twin
from maglev.controllers.current import CurrentLoop, design_current_loop


@pytest.fixture(scope="module")
def params():
    return twin.Plant().params


def test_quanser_gains(params):
    d = design_current_loop(params)
    assert d.kp_V_per_A == pytest.approx(220, rel=5e-3)
    assert d.ki_V_per_A_s == pytest.approx(50430, rel=5e-3)


def test_design_specification_is_met_in_continuous_time(params):
    """The closed loop K_c(K_p s + K_i)/(τ_c s² + (1 + K_c K_p)s + K_c K_i) has the designed ζ, ω_n."""
    d = design_current_loop(params)
    kc, tau = 1 / params.resistance_ohm, params.coil_time_constant_s
    omega_sq = kc * d.ki_V_per_A_s / tau
    two_zeta_omega = (1 + kc * d.kp_V_per_A) / tau
    assert math.sqrt(omega_sq) == pytest.approx(d.omega_n_rad_s, rel=1e-12)
    assert two_zeta_omega / (2 * math.sqrt(omega_sq)) == pytest.approx(d.zeta, rel=1e-12)
    assert d.zeta == pytest.approx(0.8007, rel=1e-3)  # 1.5 % overshoot


def test_command_limit_integrator_clamp_and_rail(params):
    loop = CurrentLoop(design_current_loop(params), 1e-3, voltage_limit_V=24.0)
    # a 10 A command is limited to 3 A: the error is 3 A, so V = sat(220·3 + 0) = 24 V
    assert loop.step(10.0, 0.0) == 24.0
    for _ in range(100):
        loop.step(10.0, 0.0)
    assert loop.integrator.state == 24.0  # clamped, not wound up
    # a negative command is limited to 0 A
    loop.reset()
    assert loop.step(-5.0, 0.0) == 0.0


def test_bad_settings_are_rejected(params):
    with pytest.raises(ValueError, match="overshoot"):
        design_current_loop(params, overshoot=1.5)
    with pytest.raises(ValueError, match="peak_time_s"):
        design_current_loop(params, peak_time_s=0.0)
