"""The position controllers a run can name.

A run names its controller by one string:

- a built-in (``eimc``, ``piv``, ``imc``, ``lqr``, ``mpc``);
- a name installed through the ``maglev.controllers`` entry-point group, whose value is
  ``module:attr`` (a user's package adds to the registry by installing itself);
- ``module:attr`` directly, for a controller that is importable but not installed.

``attr`` is a class or a factory called as ``attr(params, plant)``: ``params`` an instance of
its parameter schema (``attr.Params``, a pydantic model; none declared: it takes no
parameters) and ``plant`` a :class:`sim.design.DesignPlant`.  It returns a position
controller (``controllers.base.PositionController``).  Its label in tables and figures is
``attr.label`` if given, else the registered name.  See ``docs/controllers.md``.

Resolving a name imports only what that name needs, so ``maglev list`` and ``maglev --help``
stay fast.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import os
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from types import ModuleType
from typing import TYPE_CHECKING, Any, TypeAlias

from pydantic import BaseModel, ConfigDict, ValidationError

from maglev.controllers.base import PositionController
from maglev.sim.design import DesignPlant  # the aliases below name both at run time (a run imports them anyway)
from maglev.sim.errors import ConfigError, where

if TYPE_CHECKING:
    from typing_extensions import TypeIs

#: A class or factory of ``(params, plant)`` that returns a position controller.  ``params``
#: is an instance of the factory's own ``Params`` schema, a different pydantic model for each
#: factory: no one type names them all, hence ``Any``.
ControllerFactory: TypeAlias = Callable[[Any, DesignPlant], PositionController]

#: What ``controller=`` takes in Python: a registered name or ``module:attr``, a class or
#: factory of ``(params, plant)``, or a ready controller object.
ControllerLike: TypeAlias = str | ControllerFactory | PositionController

ENTRY_POINT_GROUP = "maglev.controllers"

#: The attribute of a class or factory that holds its parameter schema (``attr.Params``)
PARAMS_ATTRIBUTE = "Params"

#: The built-ins: name → (where the factory is, one line about it)
BUILTIN = {
    "eimc": ("maglev.sim.builtin:eimc", "enhanced IMC, K0–K3 (paper section 4)"),
    "piv": ("maglev.sim.builtin:piv", "PIV + feed-forward, Quanser's design (the paper's baseline [15])"),
    "imc": ("maglev.sim.builtin:imc", "conventional IMC (paper section 3): unstable on this plant by design"),
    "lqr": (
        "maglev.sim.builtin:lqr",
        "discrete LQR + integral action + steady-state Kalman filter on the chain model (beyond the paper)",
    ),
    "mpc": (
        "maglev.sim.builtin:mpc",
        "constrained linear MPC on the named chain: the 0–3 A box and the ±24 V rail, OSQP (beyond the paper)",
    ),
}


class NoParams(BaseModel):
    """The parameter schema of a controller that declares none: it accepts no keys."""

    model_config = ConfigDict(frozen=True, extra="forbid")


@dataclass(frozen=True)
class ControllerSpec:
    """A resolved controller: how to build it, what it accepts, what to call it."""

    ref: str  # what a configuration stores: a registered name or module:attr
    label: str
    factory: ControllerFactory
    params: type[BaseModel]
    description: str = ""

    def validate_params(self, values: Mapping[str, Any]) -> BaseModel:
        """``values`` checked by the controller's own schema (typed values; ConfigError naming
        ``controller.KEY`` on an unknown key or a bad value)."""
        try:
            # extra="forbid" whatever the schema's own config: a mistyped key is an error, never ignored
            return self.params.model_validate(dict(values), strict=True, extra="forbid")
        except ValidationError as error:
            from maglev.sim.fields import config_error

            raise config_error(
                error,
                prefix="controller.",
                unknown=f"not a parameter of {self.ref}",
                allowed=[f"controller.{key}" for key in self.params.model_fields],
            ) from None

    def accepts(self, key: str) -> bool:
        return key in self.params.model_fields


def spec_of(obj: object, ref: str | None = None, label: str | None = None, description: str = "") -> ControllerSpec:
    """The spec of a class or factory of ``(params, plant)``."""
    if not callable(obj):
        raise ConfigError(f"controller = {ref or obj!r}: must name a class or a factory of (params, plant)")
    factory: ControllerFactory = obj  # a callable; _check_factory reads its signature
    _check_factory(factory, ref)
    params = getattr(factory, PARAMS_ATTRIBUTE, None) or NoParams
    if not (inspect.isclass(params) and issubclass(params, BaseModel)):
        raise ConfigError(f"controller = {ref!r}: its Params must be a pydantic model, not {params!r}")
    name = ref or _default_ref(factory)
    doc = (inspect.getdoc(factory) or "").strip().splitlines()
    return ControllerSpec(
        ref=name,
        label=label or getattr(factory, "label", None) or name.rpartition(":")[2],
        factory=factory,
        params=params,
        description=description or (doc[0] if doc else ""),
    )


def _check_factory(obj: ControllerFactory, ref: str | None) -> None:
    """A class must have the controller's step() and reset(); a class or function must take
    (params, plant).  What cannot be introspected (a builtin) is taken on trust."""
    what = ref or repr(obj)
    if inspect.isclass(obj) and not all(callable(getattr(obj, m, None)) for m in ("step", "reset")):
        raise ConfigError(
            f"controller = {what!r}: the class {obj.__qualname__} has no step() and reset(): not a position controller"
        )
    try:
        inspect.signature(obj).bind(None, None)
    except TypeError:
        raise ConfigError(
            f"controller = {what!r}: must be called as factory(params, plant), and "
            f"{getattr(obj, '__qualname__', obj)}{inspect.signature(obj)} cannot be"
        ) from None
    except ValueError:  # no signature to read
        pass


def import_users_module(module_name: str) -> ModuleType:
    """``importlib.import_module``, with the current directory searched last when the module is
    found nowhere else: ``maglev run --controller mine:Law`` finds ``./mine.py`` as ``python -m
    maglev`` does (appended to ``sys.path``, so a file there never shadows an installed module)."""
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        here = os.getcwd()
        if error.name != module_name.partition(".")[0] or here in sys.path or "" in sys.path:
            raise
        sys.path.append(here)
        return importlib.import_module(module_name)


def _import(path: str, ref: str) -> object:
    """``module:attr`` imported: a ConfigError naming ``ref`` if the text is not of that form, or
    if the module cannot be imported (whatever the user's module raised: its type, message and
    line) or lacks the attribute."""
    module_name, _, attr = path.partition(":")
    if not module_name.strip() or not attr.strip():
        raise ConfigError(f"controller = {ref!r}: must be a name, or module:attr with both parts")
    try:
        obj: object = import_users_module(module_name)
    except ModuleNotFoundError as error:
        if error.name is None or not (module_name + ".").startswith(error.name + "."):
            raise ConfigError(f"controller = {ref!r}: could not import {module_name} ({where(error)})") from error
        raise ConfigError(f"controller = {ref!r}: cannot import {path!r} ({error})") from None
    except Exception as error:  # the user's module: anything it raises is their input's fault
        raise ConfigError(f"controller = {ref!r}: could not import {module_name} ({where(error)})") from error
    try:
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError as error:
        raise ConfigError(f"controller = {ref!r}: cannot import {path!r} ({error})") from None
    return obj


@functools.lru_cache(maxsize=1)
def installed() -> dict[str, str]:
    """Controllers installed through the ``maglev.controllers`` entry points: name → module:attr."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name not in BUILTIN}


#: controllers registered in this process by ``register`` (objects that may not be importable)
_LOCAL: dict[str, ControllerSpec] = {}
#: the objects registered here, by identity: id → (the object, its ref).  Holding the object
#: keeps its id from being reused.
_BY_IDENTITY: dict[int, tuple[object, str]] = {}


def _unique_ref(obj: object, ref: str) -> str:
    """``ref`` for ``obj``, or ``ref#2``, ``ref#3``… if another object holds it: two objects are two
    controllers, however alike their names (the same object always gets the same ref)."""
    known = _BY_IDENTITY.get(id(obj))
    if known is not None and known[0] is obj:
        return known[1]
    taken = {ref_ for _, ref_ in _BY_IDENTITY.values()} | set(BUILTIN) | set(installed())
    unique, n = ref, 2
    while unique in taken:
        unique = f"{ref}#{n}"
        n += 1
    _BY_IDENTITY[id(obj)] = (obj, unique)
    return unique


def register(obj: str | ControllerFactory, name: str | None = None) -> str:
    """Register a class or factory in this process; returns the name a configuration uses.

    An importable object is named by its ``module:attr`` (so worker processes can import it);
    one defined where it cannot be imported (a test function, ``__main__``) is kept here, for
    in-process runs only, by identity: two such classes of one name are two controllers."""
    if isinstance(obj, str):
        resolve(obj)
        return obj
    if not callable(obj):
        raise ConfigError(f"controller = {obj!r}: must be a name, module:attr, a class or a factory of (params, plant)")
    ref, importable = name or _default_ref(obj), name is None and hasattr(obj, "__qualname__")
    if importable and "<locals>" not in ref and obj.__module__ != "__main__":
        try:
            if _import(ref, ref) is obj:
                return ref
        except ConfigError:
            pass
    if name is None:
        ref = _unique_ref(obj, ref)
    _LOCAL[ref] = spec_of(obj, ref)
    return ref


def _default_ref(obj: object) -> str:
    """``module:qualname`` of a class or function; of what a ``functools.partial`` wraps, or of a
    callable object's class, for the factories that have no name of their own."""
    target = obj.func if isinstance(obj, functools.partial) else obj
    if not hasattr(target, "__qualname__"):
        target = type(target)
    return f"{getattr(target, '__module__', None) or 'user'}:{target.__qualname__}"


def register_instance(controller: PositionController) -> str:
    """Register a ready controller object: a configuration naming it gets that very object
    (for in-process runs: ``maglev.run(controller=instance)``, the pytest fixture).

    Objects are kept by identity: its ref is its label (``user:LABEL`` if a built-in or
    installed controller has that name), and a second object of the same label gets
    ``LABEL#2``, so that two objects give two runs, each stepping its own object."""
    label = getattr(controller, "label", None) or type(controller).__name__
    base = label if label not in BUILTIN and label not in installed() else f"user:{label}"
    ref = _unique_ref(controller, base)
    label += ref[len(base) :].replace("#", " #")  # "Hold", "Hold #2": tables tell them apart

    def factory(params: object, plant: DesignPlant) -> PositionController:
        return controller

    _LOCAL[ref] = ControllerSpec(
        ref=ref,
        label=label,
        factory=factory,
        params=NoParams,
        description=f"the {type(controller).__name__} object given",
    )
    return ref


def as_ref(controller: ControllerLike) -> str:
    """What a configuration stores for ``controller``: a name or module:attr as given, a class
    or factory registered by :func:`register`, or an instance by :func:`register_instance`."""
    if isinstance(controller, str):
        return controller
    if _is_instance(controller):
        return register_instance(controller)
    return register(controller)


def _is_instance(controller: ControllerFactory | PositionController) -> TypeIs[PositionController]:
    """A ready controller object: not a class or function (a factory), and it has a ``step()`` method."""
    if inspect.isclass(controller) or inspect.isfunction(controller):
        return False
    return callable(getattr(controller, "step", None))


def names() -> dict[str, str]:
    """Every name a configuration may use without ``module:attr``, with its description."""
    return {name: text for name, (_, text) in BUILTIN.items()} | dict(installed().items())


@functools.lru_cache(maxsize=64)
def _resolve_cached(ref: str) -> ControllerSpec:
    if ref in BUILTIN:
        path, text = BUILTIN[ref]
        return spec_of(_import(path, ref), ref, label=ref.upper(), description=text)
    if ref in installed():
        return spec_of(_import(installed()[ref], ref), ref)
    if ":" in ref:
        return spec_of(_import(ref, ref), ref)
    allowed = ", ".join(names())
    raise ConfigError(f"controller = {ref!r}: must be one of {allowed}, or module:attr")


def resolve(ref: str) -> ControllerSpec:
    """The spec a configuration's ``controller`` names (ConfigError if it names none)."""
    if not isinstance(ref, str):
        raise ConfigError(f"controller = {ref!r}: must be a name or module:attr")
    if ref in _LOCAL:
        return _LOCAL[ref]
    return _resolve_cached(ref)
