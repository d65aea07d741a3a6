"""The plant's quantities (``twin.quantities``): one row each, and every list of them derived.

Each consumer must see exactly the table's rows, so that adding a constant is one row."""

import math

import pytest

from maglev.calibrate import constants as calibration
from maglev.gym.options import PLANT_FRACTIONS, DomainRandomization
from maglev.report.measure import MISMATCH
from maglev.sim.config import RunConfig
from maglev.twin.model import load_model
from maglev.twin.params import PLUGIN_KEYS, PlantParams
from maglev.twin.quantities import QUANTITIES, RANGE_FACTOR, Where, quantity, select
from maglev.twin.sensor import SensorParams


def names(**flags):
    return [q.name for q in select(**flags)]


@pytest.mark.parametrize("q", select(run_setting=True, in_model=True), ids=lambda q: q.name)
def test_a_run_setting_reaches_the_model_a_run_simulates(q):
    """A consumer's check: the setting, set as a user sets it, is the constant the run's model holds."""
    value = (q.nominal + q.high) / 2 if q.ladder else q.nominal * 1.1  # a ladder term: turned on
    config = RunConfig().with_overrides({q.name: str(value)})  # as --set NAME=VALUE gives it
    assert q.read(load_model(**config.plant_overrides())) == pytest.approx(value, rel=1e-12)


def test_what_calibration_writes_a_run_takes_and_what_randomisation_draws_the_model_holds():
    """calibrated.toml's keys (every fitted quantity) are run settings a run accepts at their
    nominal values; every randomised plant fraction names a quantity the model holds."""
    config = RunConfig().with_overrides({name: quantity(name).nominal for name in calibration.PLANT_NAMES})
    assert PlantParams.from_model(load_model(**config.plant_overrides())) == PlantParams.from_model(load_model())
    RunConfig().with_overrides({"delay_ms": 1.0, **{n: quantity(n).nominal for n in calibration.SENSOR_NAMES}})
    ladder = {n: (quantity(n).nominal + quantity(n).high) / 2 for n in calibration.LADDER_NAMES}  # a chosen rung
    assert RunConfig().with_overrides(ladder).plant_overrides().keys() >= {n for n in ladder if quantity(n).in_model}
    fields = set(DomainRandomization.model_fields)
    for name, fraction in PLANT_FRACTIONS.items():
        assert fraction in fields and quantity(name).read(load_model()) == quantity(name).nominal
    assert set(MISMATCH) <= {q.name for q in select(randomisable=True)} and all(0 < v < 1 for v in MISMATCH.values())


def test_names_are_unique_and_carry_the_unit():
    assert len({q.name for q in QUANTITIES}) == len(QUANTITIES)
    for q in QUANTITIES:
        assert quantity(q.name) is q
        assert q.randomisable == (q.spread > 0), q.name  # a spread only where a draw uses it
        assert 0 <= q.spread < 1, q.name  # a draw of ± spread keeps the constant positive
    with pytest.raises(ValueError, match="unknown quantity 'nope'; allowed: mass_kg"):
        quantity("nope")


def test_the_nominal_values_are_the_models_and_the_sensors():
    params = PlantParams.from_model(load_model())
    field = {key: name for name, key in PLUGIN_KEYS.items()}  # a plugin row's PlantParams field, SI
    for q in select(in_model=True):
        if q.where is Where.PLUGIN:
            assert q.nominal * q.si_per_unit == pytest.approx(getattr(params, field[q.key]), rel=1e-15), q.name
        elif q.where is not Where.TIMESTEP:
            assert q.nominal == getattr(params, q.name), q.name
    assert quantity("timestep_s").nominal == load_model().opt.timestep
    sensor = SensorParams()
    assert quantity("sensor_gain_mm_per_V").nominal == pytest.approx(sensor.sensitivity_m_per_V * 1e3, rel=1e-15)
    assert quantity("sensor_offset_mm").nominal == sensor.offset_m * 1e3
    assert RunConfig().sensor_gain_mm_per_V == quantity("sensor_gain_mm_per_V").nominal


@pytest.mark.parametrize("q", select(in_model=True), ids=lambda q: q.name)
def test_each_model_quantity_is_written_into_the_mjcf_and_read_back(q):
    value = q.nominal * 1.25 if q.nominal else (q.low + q.high) / 2  # a ladder term off at 0: on
    model = load_model(**{q.name: value})
    assert q.read(model) == pytest.approx(value, rel=1e-12)
    for other in select(in_model=True):
        if other is not q:
            assert other.read(model) == other.nominal, (q.name, other.name)


def test_ranges_bound_the_run_settings():
    for q in select(run_setting=True):
        assert q.low < q.high and q.low <= q.nominal <= q.high, q.name
        assert q.ladder or q.low < q.nominal, q.name  # only a ladder term sits at its bound (off)
        if q.bounds is None:
            assert math.isclose(q.high / q.low, RANGE_FACTOR**2)
    km = quantity("km")
    RunConfig().with_overrides({"km": km.high})
    with pytest.raises(Exception, match=r"km = .*within a factor 100 of the model's 6.5308e-05 N·m²/A² \(\["):
        RunConfig().with_overrides({"km": km.high * 1.01})  # every number with its unit
    with pytest.raises(Exception, match="sensor_offset_mm"):
        RunConfig().with_overrides({"sensor_offset_mm": quantity("sensor_offset_mm").high + 1})
