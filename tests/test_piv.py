import pytest

from maglev import twin
from maglev.controllers.piv import PIV, VelocityFilter, design_piv


@pytest.fixture(scope="module")
def params():
    return twin.Plant().params


def test_quanser_gains_at_6mm(params):
    d = design_piv(params, 0.006)
    assert d.kp_A_per_m == pytest.approx(-194.2, rel=5e-3)
    assert d.kv_A_s_per_m == pytest.approx(-2.477, rel=5e-3)
    assert d.ki_A_per_m_s == pytest.approx(-489.5, rel=5e-3)
    assert d.kff_A_per_m == pytest.approx(142.93, rel=5e-3)


def test_velocity_filter_matches_eq_36s_coefficients():
    f = VelocityFilter()
    assert f.omega_rad_s**2 == pytest.approx(222066, rel=1e-4)
    assert f.den[1] == pytest.approx(848.23, rel=1e-4)


def test_closed_loop_poles_are_the_designed_ones(params):
    """Gap dynamics linearised: s²Δx = ω_b²Δx − (2g/I_c0)ΔI.  With ΔI = Kp·e + Ki∫e − Kv·s·Δx
    (ideal velocity), the characteristic polynomial must be (s² + 2ζωs + ω²)(s + p₀)."""
    import numpy as np

    gap = 0.006
    d = design_piv(params, gap)
    g, i0 = params.gravity_m_s2, params.equilibrium_current_A(gap)
    b = 2 * g / i0
    w2 = 2 * g / gap
    # x = (∫Δx, Δx, Δẋ); e = −Δx for a constant set-point
    a = np.array([[0, 1, 0], [0, 0, 1], [b * d.ki_A_per_m_s, w2 + b * d.kp_A_per_m, b * d.kv_A_s_per_m]])
    poles = np.sort_complex(np.linalg.eigvals(a))
    from maglev.controllers.base import overshoot_damping

    zeta = overshoot_damping(0.05)
    omega = 4 / (zeta * 0.3)
    expected = np.sort_complex(np.roots(np.polymul([1, 2 * zeta * omega, omega**2], [1, 30.0])))
    np.testing.assert_allclose(poles, expected, rtol=1e-9)


def test_feed_forward_alone_holds_the_ball_at_the_reference(params):
    piv = PIV(design_piv(params, 0.006), 1e-3)
    piv.reset(0.009)
    # at rest on target: e = 0, v̂ = 0, ∫e = 0 → I = Kff·x_d, the equilibrium current at 9 mm
    assert piv.step(0.0, 0.009, 0.009) == pytest.approx(params.equilibrium_current_A(0.009), rel=1e-12)


def test_bad_design_inputs_are_rejected(params):
    with pytest.raises(ValueError, match="gap_m"):
        design_piv(params, 0.0)
    with pytest.raises(ValueError, match="settling_time_s"):
        design_piv(params, 0.006, settling_time_s=-1)
