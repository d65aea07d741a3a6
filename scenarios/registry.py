"""The scenarios a command can name, as the controllers' registry (``sim.registry``) names controllers.

A run, sweep, view or report names its scenario by one string:

- a built-in (``servo``, ``regulatory``, ``delay``, ``compare``, ``imc-unstable``, ``step``,
  ``current-step``; ``_`` may stand for ``-``);
- a name installed through the ``maglev.scenarios`` entry-point group, whose value is
  ``module:attr`` (a user's package adds its experiments by installing itself);
- a name given to :func:`register_scenario` in this process;
- ``module:attr`` directly, for a scenario that is importable but not installed.

``attr`` is a :class:`scenarios.scenario.Scenario`.  Every command resolves the name with
:func:`get`, so a user's experiment runs through all of them.  A scenario registered in this
process reaches a sweep's local worker processes, which are forked from it; a Dask cluster's
workers import it, so name it by ``module:attr`` or an entry point there.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Mapping
from importlib.metadata import entry_points

from maglev.scenarios import compare, current_step, delay, imc_unstable, regulatory, servo, step
from maglev.scenarios.scenario import Scenario
from maglev.sim.errors import ConfigError
from maglev.sim.registry import import_users_module

ENTRY_POINT_GROUP = "maglev.scenarios"

#: the built-in scenarios, by name
BUILTIN: dict[str, Scenario] = {
    m.SCENARIO.name: m.SCENARIO for m in (servo, regulatory, delay, compare, imc_unstable, step, current_step)
}

#: scenarios registered in this process by ``register_scenario``
_LOCAL: dict[str, Scenario] = {}


@functools.lru_cache(maxsize=1)
def installed() -> dict[str, str]:
    """Scenarios installed through the ``maglev.scenarios`` entry points: name → module:attr."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name not in BUILTIN}


def register_scenario(scenario: Scenario, name: str | None = None) -> str:
    """Register ``scenario`` in this process under ``name`` (default: its own ``name``);
    returns the name the commands take.  A built-in's name cannot be taken."""
    if not isinstance(scenario, Scenario):
        raise ConfigError(f"scenario = {scenario!r}: must be a maglev.scenarios.scenario.Scenario")
    key = name or scenario.name
    if key in BUILTIN or ":" in key:
        raise ConfigError(f"scenario name = {key!r}: must not be a built-in's ({', '.join(BUILTIN)}) or contain ':'")
    _LOCAL[key] = scenario
    return key


def names() -> dict[str, str]:
    """Every name a command takes without ``module:attr``, with its title (installed ones imported)."""
    return {name: get(name).title for name in _names()}


def get(name: str) -> Scenario:
    """The scenario ``name`` names (module docstring); ConfigError naming it if none."""
    if not isinstance(name, str):
        raise ConfigError(f"scenario = {name!r}: must be a name or module:attr")
    if name in _LOCAL:
        return _LOCAL[name]
    if ":" in name:
        return _import(name, name)
    key = name.replace("_", "-")
    if key in BUILTIN:
        return BUILTIN[key]
    if name in installed():
        return _import(installed()[name], name)
    raise ConfigError(f"scenario = {name!r}: must be one of {', '.join(_names())}, or module:attr")


def _names() -> list[str]:
    return list(dict.fromkeys([*BUILTIN, *installed(), *_LOCAL]))


@functools.lru_cache(maxsize=64)
def _import(path: str, name: str) -> Scenario:
    module_name, _, attr = path.partition(":")
    try:
        obj: object = import_users_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError, ValueError) as error:
        raise ConfigError(f"scenario = {name!r}: cannot import {path!r} ({error})") from None
    if not isinstance(obj, Scenario):
        raise ConfigError(f"scenario = {name!r}: {path!r} is a {type(obj).__name__}, not a Scenario")
    return obj


class _Scenarios(Mapping[str, Scenario]):
    """Every scenario by name, built-in, installed and registered (a read-only, live view)."""

    def __getitem__(self, name: str) -> Scenario:
        if name not in _names():
            raise KeyError(name)
        return get(name)

    def __iter__(self) -> Iterator[str]:
        return iter(_names())

    def __len__(self) -> int:
        return len(_names())


#: every scenario a command can name without ``module:attr`` (``maglev list``, ``maglev.scenarios``)
SCENARIOS: Mapping[str, Scenario] = _Scenarios()
