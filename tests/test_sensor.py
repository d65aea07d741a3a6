import numpy as np
import pytest

from twin import CurrentSensor, PositionSensor, SensorParams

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


@pytest.mark.parametrize("field, value", [("sensitivity_m_per_V", 0.0), ("noise_std_m", -1.0),
                                          ("adc_bits", 0), ("adc_range_V", -10.0)])
def test_bad_sensor_settings_are_rejected(field, value):
    with pytest.raises(ValueError, match=field):
        SensorParams(**{field: value})
