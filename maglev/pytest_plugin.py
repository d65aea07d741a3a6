"""The ``maglev_scenario`` pytest fixture, installed with the package (entry point ``pytest11``).

A user's test of their own controller is three lines::

    def test_my_controller_tracks(maglev_scenario):
        result = maglev_scenario("servo", controller=MyController, duration_s=10)
        assert result.status == "ok" and result.metrics["tracking_rms_error_mm"] < 0.1

``controller=`` takes what ``--controller`` takes (a registered name, ``module:attr``), a
class or factory of ``(params, plant)``, or a ready controller object; any other keyword is a
run setting (``maglev config --schema``), ``controller_params={...}`` the controller's own.
Importing this plugin imports nothing heavy: the twin loads when the fixture is first used.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any, Protocol

import pytest

if TYPE_CHECKING:
    from maglev.api import ScenarioRuns
    from maglev.sim.registry import ControllerLike


class MaglevScenario(Protocol):
    """The ``maglev_scenario`` fixture's type (``maglev.api.scenario_result``), for a test's
    annotation: ``def test_it(maglev_scenario: MaglevScenario)``."""

    def __call__(
        self,
        scenario: str = ...,
        controller: ControllerLike | None = ...,
        *,
        against: Iterable[ControllerLike] = ...,
        controller_params: Mapping[str, Any] | None = ...,
        **values: Any,
    ) -> ScenarioRuns: ...


@pytest.fixture
def maglev_scenario() -> MaglevScenario:
    """A function: ``maglev_scenario(name, controller=None, **settings)`` → the scenario's
    result (``.status``, ``.metrics``, ``.trace``, and ``.runs`` for every variant)."""
    from maglev.api import scenario_result

    return scenario_result
