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


def test_rest_gap_and_lift_off_current_are_the_plants():
    p = twin.Plant().params
    # on the post at T_b = 14 mm; the contact lets it sink 2 µm, within the 10 µm tolerance
    assert p.on_post_gap_m == pytest.approx(0.014 - 1e-5, abs=1e-12)
    # I_c0(T_b) = T_b·√(2·M·g/K_m) = 14 mm·√(2·0.068·9.81/6.5308e-5) = 2.00 A ≤ 24 V/11 Ω = 2.18 A
    assert p.lift_off_current_A == pytest.approx(0.014 * math.sqrt(2 * 0.068 * 9.81 / 6.5308e-5), rel=1e-9)
    assert p.can_lift_off
    # a ball 20 % heavier needs 2.19 A: beyond the rail's 2.18 A
    heavier = PlantParams(**(p.__dict__ | {"mass_kg": 0.068 * 1.2}))
    assert heavier.lift_off_current_A > p.voltage_limit_V / p.resistance_ohm and not heavier.can_lift_off
