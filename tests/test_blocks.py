"""The discrete blocks against scipy.signal.dlsim and their difference equations."""

import numpy as np
import pytest
import scipy.signal

from maglev.controllers.blocks import ClampedIntegrator, DelayLine, DiscreteTF, filtered_derivative, saturate

DT = 1e-3
RNG = np.random.default_rng(0)
U = RNG.normal(size=400)

CASES = [
    ([1.0], [0.0175, 1.0]),  # first-order lag
    ([0.0175, 1.0], [0.2, 1.0]),  # lead/lag (K1's shape)
    ([222066.0, 0.0], [1.0, 848.23, 222066.0]),  # the 75 Hz velocity filter of K3
    ([-0.007], [0.0175**2, 0.0, -1.0]),  # the unstable ball (eq. 32), short run
    ([2.5], [1.0]),  # static gain
]


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
@pytest.mark.parametrize("num, den", CASES)
@pytest.mark.parametrize("method", ["zoh", "tustin", "foh"])
def test_discrete_tf_matches_dlsim(num, den, method):
    block = DiscreteTF(num, den, DT, method)
    ours = np.array([block.step(u) for u in U])
    if len(den) == 1:
        expected = U * num[0] / den[0]
    else:
        b, a, _ = scipy.signal.cont2discrete((num, den), DT, method=method)
        _, y = scipy.signal.dlsim((np.squeeze(b), a, DT), U)
        expected = y[:, 0]
    np.testing.assert_allclose(ours, expected, rtol=1e-9, atol=1e-12 * np.max(np.abs(expected)))


def test_initial_output_and_reset():
    block = DiscreteTF([0.0175, 1.0], [0.2, 1.0], DT)
    first = block.step(1.0)
    assert first == pytest.approx(block.num_z[0])
    block.step(3.0)
    block.reset()
    assert block.step(1.0) == first


def test_reset_to_rest_with_a_constant_input():
    block = DiscreteTF([222066.0, 0.0], [1.0, 848.23, 222066.0], DT)  # a derivative: 0 at rest
    block.reset(0.014)
    assert [block.step(0.014) for _ in range(5)] == pytest.approx([0.0] * 5, abs=1e-12)
    lag = DiscreteTF([0.0175, 1.0], [0.2, 1.0], DT)
    lag.reset(2.0)
    assert lag.step(2.0) == pytest.approx(2.0, rel=1e-12)


def test_dc_gain_is_preserved_by_tustin_and_zoh():
    for method in ("tustin", "zoh"):
        assert DiscreteTF([3.0, 2.0], [0.1, 1.0, 4.0], DT, method).dc_gain() == pytest.approx(0.5, rel=1e-9)


def test_improper_and_bad_transfer_functions_are_rejected():
    with pytest.raises(ValueError, match="improper"):
        DiscreteTF([1.0, 0.0], [1.0], DT)
    with pytest.raises(ValueError, match="dt"):
        DiscreteTF([1.0], [1.0, 1.0], 0.0)


def test_filtered_derivative_is_a_pd_at_low_frequency_and_capped_at_high():
    pd = filtered_derivative(gain=2.0, tau_s=0.0175, tau_filter_s=0.002, dt=DT)
    assert pd.dc_gain() == pytest.approx(2.0)
    # Tustin maps s = ∞ to z = −1: the gain there is K·τ/τ_f
    b, a = np.polyval(pd.num_z[::-1], -1.0), np.polyval(pd.den_z[::-1], -1.0)
    assert abs(b / a) == pytest.approx(2.0 * 0.0175 / 0.002, rel=1e-9)
    with pytest.raises(ValueError, match="tau_filter_s"):
        filtered_derivative(1.0, 0.01, 0.0, DT)


@pytest.mark.parametrize("n", [0, 1, 3, 10])
def test_delay_line_timing(n):
    line = DelayLine(n)
    out = [line.step(u) for u in U[:50]]
    assert out[:n] == [0.0] * n
    assert out[n:] == list(U[: 50 - n])


def test_delay_line_rejects_fractional_or_negative_delays():
    for bad in (-1, 1.5):
        with pytest.raises(ValueError, match="whole number"):
            DelayLine(bad)


def test_clamped_integrator_integrates_and_clamps():
    integ = ClampedIntegrator(gain=2.0, dt=DT, low=-1.0, high=1.0)
    out = [integ.step(100.0) for _ in range(10)]
    assert out[0] == 0.0
    assert out[1] == pytest.approx(2.0 * DT * 100.0)
    assert max(out) == 1.0  # clamped, not wound up
    # the clamp means the way back starts at once (no windup to unwind)
    assert integ.step(-100.0) == 1.0 and integ.step(-100.0) == pytest.approx(1.0 - 0.2)


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_clamped_integrator_matches_dlsim_inside_the_limits():
    integ = ClampedIntegrator(gain=3.0, dt=DT, low=-1e9, high=1e9)
    ours = np.array([integ.step(u) for u in U])
    _, y = scipy.signal.dlsim(([0.0, 3.0 * DT], [1.0, -1.0], DT), U)
    np.testing.assert_allclose(ours, y[:, 0], rtol=1e-12, atol=1e-15)


def test_saturate_passes_nan():
    assert saturate(5.0, 0.0, 3.0) == 3.0 and saturate(-1.0, 0.0, 3.0) == 0.0
    assert np.isnan(saturate(float("nan"), 0.0, 3.0))
