import math

import pytest

from maglev import twin
from maglev.twin import PlantParams


def test_parameters_read_from_the_model():
    p = twin.Plant().params
    assert p.mass_kg == 0.068
    assert p.radius_m == 0.0127
    assert p.km == 6.5308e-5
    assert p.travel_m == pytest.approx(0.014, abs=1e-12)
    assert p.resistance_ohm == 11
    assert p.voltage_limit_V == 24


def test_derived_quantities_of_eq_32():
    p = twin.Plant().params
    assert p.equilibrium_current_A(0.006) == pytest.approx(0.8576, rel=1e-3)
    assert p.gain_m_per_A == pytest.approx(0.0070, rel=1e-2)
    assert p.gain_m_per_A == pytest.approx(0.006 / p.equilibrium_current_A(0.006), rel=1e-12)
    assert p.ball_pole_rad_s(0.006) == pytest.approx(57.18, rel=1e-3)
    assert p.time_constant_s(0.006) == pytest.approx(0.0175, rel=1e-3)
    assert p.ball_pole_rad_s(0.009) == pytest.approx(46.7, rel=1e-3)


@pytest.mark.parametrize("field", ["mass_kg", "km", "inductance_H", "coil_resistance_ohm"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan])
def test_invalid_parameters_are_rejected(field, value):
    good = twin.Plant().params.__dict__ | {field: value}
    with pytest.raises(ValueError, match=field):
        PlantParams(**good)


def test_load_model_rejects_unknown_and_bad_overrides():
    with pytest.raises(ValueError, match="colour"):
        twin.load_model(colour=1.0)
    with pytest.raises(ValueError, match="mass_kg"):
        twin.load_model(mass_kg=-0.1)
    assert twin.PlantParams.from_model(twin.load_model(mass_kg=0.1)).mass_kg == 0.1
