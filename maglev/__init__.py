"""The MAGLEV digital twin's application and public Python API.

    import maglev
    result = maglev.run("servo", controller="piv", duration_s=10)
    result.runs[0][2]["tracking_rms_error_mm"]

- :func:`run`: a scenario with any controller (a registered name, ``module:attr``, a class or
  factory of ``(params, plant)``, or a ready object), returning its runs and metrics;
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
    from controllers.base import PositionController as PositionController
    from maglev.api import run as run
    from maglev.outputs import load_run as load_run
    from scenarios.registry import SCENARIOS as scenarios
    from sim.config import RunConfig as RunConfig
    from sim.design import DesignPlant as DesignPlant
    from sim.errors import ConfigError as ConfigError
    from sim.registry import register as register_controller

__version__ = "0.2.0"

_EXPORTS = {
    "run": "maglev.api:run",
    "load_run": "maglev.outputs:load_run",
    "RunConfig": "sim.config:RunConfig",
    "ConfigError": "sim.errors:ConfigError",
    "PositionController": "controllers.base:PositionController",
    "DesignPlant": "sim.design:DesignPlant",
    "register_controller": "sim.registry:register",
    "scenarios": "scenarios.registry:SCENARIOS",
}

#: the names of ``_EXPORTS``, sorted (a literal, so that a type checker reads it)
__all__ = [
    "ConfigError",
    "DesignPlant",
    "PositionController",
    "RunConfig",
    "load_run",
    "register_controller",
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
