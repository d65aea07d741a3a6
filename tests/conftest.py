import pytest

from maglev import twin
from tests.support import cli


@pytest.fixture
def plant():
    """A fresh twin at the default 1 kHz control rate, ideal sensors."""
    return twin.Plant(sensor=twin.SensorParams(ideal=True))


class MaglevCommand:
    """``maglev_cli("run", "servo", cwd=tmp_path)`` runs the command to its end in a child
    process (``tests.support.cli.maglev``); ``maglev_cli.start(...)`` returns it running;
    ``maglev_cli.here(...)`` runs it in this process (``tests.support.cli.in_process``: for
    refusals and options, seconds faster each)."""

    __call__ = staticmethod(cli.maglev)
    start = staticmethod(cli.start)
    here = staticmethod(cli.in_process)


@pytest.fixture(scope="session")
def maglev_cli() -> MaglevCommand:
    """The one way the tests run the command line (``tests.support.cli``)."""
    return MaglevCommand()
