"""The MAGLEV digital twin's application and public Python API.

    import maglev
    result = maglev.run("servo", controller="piv", duration_s=10)
    result.status, result.metrics["tracking_rms_error_mm"], result.trace["gap_m"]

One function per command, each with the command's semantics, keyword-only options and a typed
result (``maglev.api`` is the manual):

- :func:`run` → :class:`ScenarioRuns` (its :class:`Run` s: label, status, t_end_s, metrics,
  trace as a mapping of named columns, config);
- :func:`analyze`, :func:`design`, :func:`linearize` → :class:`AnalysisResult`, :class:`Design`,
  :class:`LinearizationResult`;
- :func:`sweep_scenario`, :func:`calibrate_recording`: ``maglev sweep`` and ``maglev
  calibrate`` (``maglev.sweep`` and ``maglev.calibrate`` are the packages that do them);
- :func:`register_scenario`: a user's own experiment, named by every command like a built-in;
- :func:`load_run`: a run written by ``maglev run`` read back;
- :class:`PositionController`: the interface a controller offers (``docs/controllers.md``);
  :func:`register_controller`; :class:`DesignPlant`: what a controller factory designs on;
- :class:`RunConfig`, :class:`ConfigError`: the run settings and the error bad input raises;
  ``SCENARIOS``: the scenarios by name (``maglev.scenarios`` is the subpackage that holds them,
  in every interpreter, whatever was imported before).

Attributes are imported on first use, so ``import maglev`` (and the ``maglev`` command's
start) stays fast.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # what ``__getattr__`` returns, for a type checker (nothing is imported at run time)
    from maglev.api import AnalysisResult as AnalysisResult
    from maglev.api import Design as Design
    from maglev.api import LinearizationResult as LinearizationResult
    from maglev.api import Run as Run
    from maglev.api import ScenarioRuns as ScenarioRuns
    from maglev.api import analyze as analyze
    from maglev.api import calibrate_recording as calibrate_recording
    from maglev.api import design as design
    from maglev.api import linearize as linearize
    from maglev.api import run as run
    from maglev.api import sweep_scenario as sweep_scenario
    from maglev.controllers.base import PositionController as PositionController
    from maglev.outputs import load_run as load_run
    from maglev.scenarios.registry import SCENARIOS as SCENARIOS
    from maglev.scenarios.registry import register_scenario as register_scenario
    from maglev.sim.config import RunConfig as RunConfig
    from maglev.sim.design import DesignPlant as DesignPlant
    from maglev.sim.errors import ConfigError as ConfigError
    from maglev.sim.registry import register as register_controller

try:
    __version__ = version("maglev-twin")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

_EXPORTS = {
    "run": "maglev.api:run",
    "analyze": "maglev.api:analyze",
    "design": "maglev.api:design",
    "linearize": "maglev.api:linearize",
    "sweep_scenario": "maglev.api:sweep_scenario",
    "calibrate_recording": "maglev.api:calibrate_recording",
    "Run": "maglev.api:Run",
    "ScenarioRuns": "maglev.api:ScenarioRuns",
    "AnalysisResult": "maglev.api:AnalysisResult",
    "Design": "maglev.api:Design",
    "LinearizationResult": "maglev.api:LinearizationResult",
    "load_run": "maglev.outputs:load_run",
    "RunConfig": "maglev.sim.config:RunConfig",
    "ConfigError": "maglev.sim.errors:ConfigError",
    "PositionController": "maglev.controllers.base:PositionController",
    "DesignPlant": "maglev.sim.design:DesignPlant",
    "register_controller": "maglev.sim.registry:register",
    "SCENARIOS": "maglev.scenarios.registry:SCENARIOS",
    "register_scenario": "maglev.scenarios.registry:register_scenario",
}

#: the names of ``_EXPORTS``, sorted (a literal, so that a type checker reads it)
__all__ = [
    "SCENARIOS",
    "AnalysisResult",
    "ConfigError",
    "Design",
    "DesignPlant",
    "LinearizationResult",
    "PositionController",
    "Run",
    "RunConfig",
    "ScenarioRuns",
    "analyze",
    "calibrate_recording",
    "design",
    "linearize",
    "load_run",
    "register_controller",
    "register_scenario",
    "run",
    "sweep_scenario",
]


def __getattr__(name: str) -> object:
    if name not in _EXPORTS:  # a subpackage (maglev.scenarios, maglev.twin …), as after its import
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as error:
            if error.name != f"{__name__}.{name}":
                raise
        raise AttributeError(f"module 'maglev' has no attribute {name!r}")
    module, _, attr = _EXPORTS[name].partition(":")
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
