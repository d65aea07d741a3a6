import numpy as np
import pytest

from maglev.twin import CurrentSensor, PositionSensor, SensorParams

TRAVEL = 0.014


def test_quantisation_step_is_20_over_4096_volts():
    params = SensorParams(noise_std_m=0.0)
    assert params.lsb_V == 20 / 4096
    sensor = PositionSensor(params, TRAVEL)
    gaps = np.linspace(0.004, 0.012, 20001)
    volts = np.array([sensor.volts(g) for g in gaps])
    steps = np.diff(np.unique(volts))
    assert np.allclose(steps, 20 / 4096, rtol=1e-9)
    # quantised gap: one count is K_B·q = 0.0138 mm, and the error is at most half of it
    measured = np.array([sensor.measure(g) for g in gaps])
    assert np.max(np.abs(measured - gaps)) <= 0.5 * 2.83e-3 * 20 / 4096 * (1 + 1e-9)


def test_zero_volts_on_the_post_and_4_95_at_the_face():
    sensor = PositionSensor(SensorParams(noise_std_m=0.0), TRAVEL)
    assert sensor.volts(TRAVEL) == 0.0
    assert sensor.volts(0.0) == pytest.approx(0.014 / 2.83e-3, abs=20 / 4096)


def test_noise_has_the_configured_sigma_and_is_seeded():
    sigma = 2e-5
    params = SensorParams(noise_std_m=sigma)
    a = PositionSensor(params, TRAVEL, seed=7)
    b = PositionSensor(params, TRAVEL, seed=7)
    c = PositionSensor(params, TRAVEL, seed=8)
    xa = np.array([a.measure(0.009) for _ in range(20000)])
    xb = np.array([b.measure(0.009) for _ in range(20000)])
    xc = np.array([c.measure(0.009) for _ in range(20000)])
    assert np.array_equal(xa, xb)
    assert not np.array_equal(xa, xc)
    # quantisation adds q²/12 of variance (q = one count in metres)
    q = 2.83e-3 * 20 / 4096
    expected = np.sqrt(sigma**2 + q**2 / 12)
    assert np.std(xa) == pytest.approx(expected, rel=0.05)
    assert np.mean(xa) == pytest.approx(0.009, abs=3 * expected / np.sqrt(20000) + q / 2)


def test_ideal_sensor_reads_the_truth():
    params = SensorParams(ideal=True, noise_std_m=1e-3)
    assert PositionSensor(params, TRAVEL).measure(0.0091234) == 0.0091234
    assert CurrentSensor(params, 1.0).measure(0.8576123) == 0.8576123


def test_current_is_read_across_the_sense_resistor():
    sensor = CurrentSensor(SensorParams(), sense_resistance_ohm=1.0)
    lsb = 20 / 4096
    for current in (0.0, 0.8576, 1.2863, 2.99):
        assert abs(sensor.measure(current) - current) <= lsb / 2 + 1e-12
        assert sensor.measure(current) / lsb == pytest.approx(round(sensor.measure(current) / lsb))


def test_default_reading_is_quansers_formula_bit_for_bit():
    """x_o = 0 and K_s = K_r change nothing: x_meas = T_b − K_B·ADC((T_b − x_b)/K_B + n)."""
    sigma, k, q = 5e-6, 2.83e-3, 20 / 4096
    sensor = PositionSensor(SensorParams(noise_std_m=sigma), TRAVEL, seed=3)
    explicit = PositionSensor(SensorParams(noise_std_m=sigma, offset_m=0.0, readout_m_per_V=k), TRAVEL, seed=3)
    noise = np.random.default_rng(3).normal(0.0, sigma / k, 4096)
    gaps = np.linspace(0.005, 0.013, 3000)
    for gap, n in zip(gaps, noise):
        expected = TRAVEL - k * (min(max(round(((TRAVEL - gap) / k + n) / q), -2048), 2047) * q)
        reading = sensor.measure(gap)
        assert reading == expected
        assert explicit.measure(gap) == reading


@pytest.mark.parametrize(
    "gain_m_per_V, offset_m", [(2.83e-3, 0.5e-3), (2.83e-3 * 1.05, 0.0), (2.83e-3 * 0.95, -0.4e-3)]
)
def test_gain_error_and_offset_follow_the_stated_equation(gain_m_per_V, offset_m):
    """Without noise, at 24 bits: x_meas = T_b − (K_r/K_s)·(T_b − x_b − x_o)."""
    params = SensorParams(sensitivity_m_per_V=gain_m_per_V, offset_m=offset_m, noise_std_m=0.0, adc_bits=24)
    sensor = PositionSensor(params, TRAVEL)
    ratio = params.readout_m_per_V / gain_m_per_V
    for gap in (0.004, 0.009, 0.0125):
        expected = TRAVEL - ratio * (TRAVEL - gap - offset_m)
        assert sensor.measure(gap) == pytest.approx(expected, abs=params.readout_m_per_V * params.lsb_V)
    # a sensor at the software's gain reads the gap plus the offset; on the post it reads −x_o/K_s
    if gain_m_per_V == params.readout_m_per_V:
        assert sensor.measure(0.009) == pytest.approx(0.009 + offset_m, abs=1e-8)
    assert sensor.volts(TRAVEL) == pytest.approx(-offset_m / gain_m_per_V, abs=params.lsb_V)


def test_ideal_sensor_ignores_gain_error_and_offset():
    params = SensorParams(ideal=True, sensitivity_m_per_V=3e-3, offset_m=4e-4)
    assert PositionSensor(params, TRAVEL).measure(0.0091234) == 0.0091234


@pytest.mark.parametrize(
    "field, value",
    [
        ("sensitivity_m_per_V", 0.0),
        ("noise_std_m", -1.0),
        ("adc_bits", 0),
        ("adc_range_V", -10.0),
        ("readout_m_per_V", -2.83e-3),
        ("offset_m", float("nan")),
        ("offset_m", float("inf")),
        ("offset_m", True),
    ],
)
def test_bad_sensor_settings_are_rejected(field, value):
    with pytest.raises(ValueError, match=field):
        SensorParams(**{field: value})


@pytest.mark.parametrize("gain_m_per_V, offset_m", [(2.83e-3, 0.0), (2.9e-3, 3e-4), (2.7e-3, -2e-4)])
def test_the_ideal_reading_and_its_inverse(gain_m_per_V, offset_m):
    params = SensorParams(sensitivity_m_per_V=gain_m_per_V, offset_m=offset_m, noise_std_m=0.0)
    gaps = np.linspace(0.001, TRAVEL, 9)
    reading = params.ideal_reading_m(gaps, TRAVEL)
    # the law without the ADC: the quantised sensor reads it to within one count
    sensor = PositionSensor(params, TRAVEL)
    for gap, ideal in zip(gaps, reading):
        assert sensor.measure(gap) == pytest.approx(ideal, abs=params.count_m)
    np.testing.assert_allclose(params.true_gap_m(reading, TRAVEL), gaps, rtol=0, atol=1e-15)


def test_the_sensors_range_covers_the_travel():
    params = SensorParams()
    low, high = params.gap_range_m(TRAVEL)
    # ±10 V at 2.83 mm/V: from T_b − 28.3 mm (above the face) to T_b + 28.3 mm (below the post)
    assert low == pytest.approx(TRAVEL - 10 * 2.83e-3, abs=params.count_m)
    assert high == pytest.approx(TRAVEL + 10 * 2.83e-3, abs=params.count_m)
    assert low < 0 < TRAVEL < high
