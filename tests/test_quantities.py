"""The plant's quantities (``twin.quantities``): one row each, and every list of them derived.

Each consumer must see exactly the table's rows, so that adding a constant is one row."""

import dataclasses
import math

import pytest

from maglev.calibrate import constants as calibration
from maglev.gym.options import PLANT_FRACTIONS, DomainRandomization
from maglev.report.measure import MISMATCH
from maglev.sim.config import PLANT_FIELDS, QUANTITY_FIELDS, RunConfig
from maglev.twin.model import OVERRIDABLE, load_model
from maglev.twin.params import PLUGIN_KEYS, PlantParams
from maglev.twin.quantities import QUANTITIES, RANGE_FACTOR, Where, quantity, select
from maglev.twin.sensor import SensorParams


def names(**flags):
    return [q.name for q in select(**flags)]


def test_every_consumer_sees_exactly_the_tables_rows():
    assert list(OVERRIDABLE) == names(in_model=True)
    assert {name: OVERRIDABLE[name] for name in OVERRIDABLE} == {q.name: q.unit for q in select(in_model=True)}
    assert list(QUANTITY_FIELDS) == names(run_setting=True)
    assert set(QUANTITY_FIELDS) <= set(RunConfig.model_fields)
    assert list(PLANT_FIELDS) == names(run_setting=True, in_model=True)
    assert list(calibration.QUANTITIES) == names(fittable=True) + ["delay_ms"]
    assert list(calibration.PLANT_NAMES) == names(fittable=True, in_model=True)
    assert list(calibration.SENSOR_NAMES) == names(fittable=True, in_model=False)
    assert list(calibration.LADDER_NAMES) == names(fittable=True, ladder=True)
    assert {f.name for f in dataclasses.fields(calibration.Constants)} == set(names(fittable=True))
    assert list(PLANT_FRACTIONS) == names(randomisable=True, in_model=True)
    assert set(PLANT_FRACTIONS.values()) <= {f.name for f in dataclasses.fields(DomainRandomization)}
    assert {q.name: q.spread for q in select(randomisable=True)} == MISMATCH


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
    with pytest.raises(Exception, match=r"km = .*within a factor 100"):
        RunConfig().with_overrides({"km": km.high * 1.01})
    with pytest.raises(Exception, match="sensor_offset_mm"):
        RunConfig().with_overrides({"sensor_offset_mm": quantity("sensor_offset_mm").high + 1})
