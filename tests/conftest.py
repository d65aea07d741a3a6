import pytest

from maglev import twin


@pytest.fixture
def plant():
    """A fresh twin at the default 1 kHz control rate, ideal sensors."""
    return twin.Plant(sensor=twin.SensorParams(ideal=True))
