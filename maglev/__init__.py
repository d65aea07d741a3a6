"""The MAGLEV digital twin's application and public Python API.

    import maglev
    result = maglev.run("servo", controller="piv", duration_s=10)
    result.runs[0][2]["tracking_rms_error_mm"]

- :func:`run`: a scenario with any controller (a registered name, ``module:attr``, a class or
  factory of ``(params, plant)``, or a ready object), returning its runs and metrics;
- :func:`register_scenario`: a user's own experiment, named by every command like a built-in;
- :func:`load_run`: a run written by ``maglev run`` read back;
- :class:`PositionController`: the interface a controller offers (``docs/controllers.md``);
- :class:`DesignPlant`: what a controller factory is given to design on;
- :class:`RunConfig`, :class:`ConfigError`: the run settings and the error bad input raises.

Attributes are imported on first use, so ``import maglev`` (and the ``maglev`` command's
start) stays fast.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # what ``__getattr__`` returns, for a type checker (nothing is imported at run time)
    from maglev.api import run as run
    from maglev.controllers.base import PositionController as PositionController
    from maglev.outputs import load_run as load_run
    from maglev.scenarios.registry import SCENARIOS as scenarios
    from maglev.scenarios.registry import register_scenario as register_scenario
    from maglev.sim.config import RunConfig as RunConfig
    from maglev.sim.design import DesignPlant as DesignPlant
    from maglev.sim.errors import ConfigError as ConfigError
    from maglev.sim.registry import register as register_controller

__version__ = "0.2.0"

_EXPORTS = {
    "run": "maglev.api:run",
    "load_run": "maglev.outputs:load_run",
    "RunConfig": "maglev.sim.config:RunConfig",
    "ConfigError": "maglev.sim.errors:ConfigError",
    "PositionController": "maglev.controllers.base:PositionController",
    "DesignPlant": "maglev.sim.design:DesignPlant",
    "register_controller": "maglev.sim.registry:register",
    "scenarios": "maglev.scenarios.registry:SCENARIOS",
    "register_scenario": "maglev.scenarios.registry:register_scenario",
}

#: the names of ``_EXPORTS``, sorted (a literal, so that a type checker reads it)
__all__ = [
    "ConfigError",
    "DesignPlant",
    "PositionController",
    "RunConfig",
    "load_run",
    "register_controller",
    "register_scenario",
    "run",
    "scenarios",
]


def __getattr__(name: str) -> object:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'maglev' has no attribute {name!r}")
    module, _, attr = _EXPORTS[name].partition(":")
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
