import subprocess
import sys
from collections.abc import Callable

import pytest

from maglev import twin


@pytest.fixture
def plant():
    """A fresh twin at the default 1 kHz control rate, ideal sensors."""
    return twin.Plant(sensor=twin.SensorParams(ideal=True))


class MaglevCommand:
    """The ``maglev`` command as a user runs it, in a child process (``python -m maglev``).

    ``maglev_cli("run", "servo", cwd=tmp_path)`` runs it to its end and returns the completed
    process (text output); ``maglev_cli.start(...)`` returns the running ``Popen``."""

    def __init__(self, *, timeout_s: float = 300.0) -> None:
        self.timeout_s = timeout_s

    def argv(self, args) -> list[str]:
        return [sys.executable, "-m", "maglev", *map(str, args)]

    def __call__(self, *args, cwd=None, env=None, timeout_s: float | None = None) -> subprocess.CompletedProcess:
        return subprocess.run(
            self.argv(args), cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s or self.timeout_s
        )

    def start(self, *args, cwd=None, env=None, preexec_fn: Callable[[], object] | None = None) -> subprocess.Popen:
        return subprocess.Popen(
            self.argv(args),
            cwd=cwd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=preexec_fn,
        )


@pytest.fixture(scope="session")
def maglev_cli() -> MaglevCommand:
    """The one way the tests run the command line (see :class:`MaglevCommand`)."""
    return MaglevCommand()
