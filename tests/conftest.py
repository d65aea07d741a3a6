import pytest

from maglev import twin
from tests.support import cli


@pytest.fixture
def plant():
    """A fresh twin at the default 1 kHz control rate, ideal sensors."""
    return twin.Plant(sensor=twin.SensorParams(ideal=True))


class MaglevCommand:
    """``maglev_cli("run", "servo", cwd=tmp_path)`` runs the command to its end
    (``tests.support.cli.maglev``); ``maglev_cli.start(...)`` returns it running."""

    __call__ = staticmethod(cli.maglev)
    start = staticmethod(cli.start)


@pytest.fixture(scope="session")
def maglev_cli() -> MaglevCommand:
    """The one way the tests run the command line (``tests.support.cli``)."""
    return MaglevCommand()
