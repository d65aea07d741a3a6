"""One typed request per command, validated once; its errors carry the field, and each front-end
names the field its own way.

A command's request is a :class:`Request`: a frozen pydantic model of the command's fields
(``SweepRequest`` for ``maglev sweep``), extra fields refused.  The two front-ends fill it and
call the same function with it:

- the Python API (``maglev.api``) passes its keywords: ``SweepRequest.of(grid={...}, ...)``;
- the command line (``maglev.commands``) parses each option's text into the field's value
  (``--grid lambda=0.2,0.3`` → ``grid={"lambda": ["0.2", "0.3"]}``), then the same.

Any error about a field is a :class:`FieldError` (a ``ConfigError``): the field, the value and
what is allowed.  ``str(error)`` names the field the Python way (``grid={...}: ...``); the
command line prints ``error.shown(CLI)`` (``--grid '...': ...``), a command module's
``OPTIONS`` mapping the fields whose option is not ``--`` and the field with ``-`` for ``_``.

The style, for a new option: a field on the command's request (a type and, if needed, one
validator raising :class:`FieldError`), its text parsed in the command module, its keyword in
``maglev.api``; no rule written twice.  (A library function a user may call directly, such as
``maglev.calibrate.calibrate``, applies the same rule again through the same helper:
``real_number``, ``names_list``.)
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Annotated, Any, Self

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
)

from maglev.sim.errors import ConfigError

_UNSET: Any = object()

#: how a front-end names a field: field → its name, e.g. "grid" → "grid=" or "--grid"
Namer = Callable[[str], str]


def python_name(field: str) -> str:
    """A field as the Python API names it: its keyword, ``grid=``."""
    return f"{field}="


#: the fields every command's options name otherwise than ``--field-name``
OPTIONS = {"out_dir": "--out", "settings": "--set"}


def option_namer(options: Mapping[str, str] | None = None) -> Namer:
    """A field as the command line names it: ``options[field]``, :data:`OPTIONS`'s, else ``--field-name``."""
    table = OPTIONS | dict(options or {})
    return lambda field: table.get(field, "--" + field.replace("_", "-"))


class FieldError(ConfigError):
    """Bad input in one field of a request: ``field``, the ``value`` given (if any) and ``detail``,
    what is wrong and what is allowed.  ``detail`` may name other fields as ``{field}`` (a flag
    as ``{force=True}``), so that each front-end names them too (``force=True``, ``--force``);
    a user's text goes into ``value``, never into ``detail``.  ``key``: the entry of a mapping
    field that is wrong (``fixed['km']='abc'`` in Python, ``--fix km='abc'`` on the command line)."""

    def __init__(self, field: str, detail: str, value: Any = _UNSET, key: str | None = None):
        self.field, self.detail, self.value, self.key = field, detail, value, key
        super().__init__(self.shown(python_name))

    def shown(self, name: Namer) -> str:
        """The error in one line, each field named by ``name``."""
        label = name(self.field)
        if self.key is not None:  # an entry: fixed['km']= in Python, --fix km= as an option
            label = f"{label[:-1]}[{self.key!r}]=" if label.endswith("=") else f"{label} {self.key}="
        if self.value is _UNSET:
            label = label.removesuffix("=")
        else:
            label += ("" if label.endswith("=") else " ") + repr(self.value)
        return f"{label}: {self.detail.format_map(_Names(name))}"


class _Names(dict[str, str]):
    def __init__(self, name: Namer):
        super().__init__()
        self.name = name

    def __missing__(self, key: str) -> str:
        field, _, flag = key.partition("=")  # "{force=True}": a flag, "force=True" or "--force"
        named = self.name(field)
        if named.endswith("="):
            return named + flag if flag else named[:-1]
        return named


def literal(text: str) -> str:
    """``text`` (a user's words, another error's message) as it reads inside a FieldError's
    ``detail``: its braces doubled, so that naming the fields leaves it as it was."""
    return text.replace("{", "{{").replace("}", "}}")


def _not_bool(kind: str) -> Any:
    """A validator for a field of ``kind`` ("whole number", "number"): true/false refused (pydantic
    takes True as 1), and a float that is not finite, each named as that kind."""

    def guard(value: Any) -> Any:
        if isinstance(value, bool):
            raise ValueError(f"a {kind}, not true/false")
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"a finite {kind}")
        return value

    return BeforeValidator(guard)


_WHOLE = _not_bool("whole number")
#: a whole number ≥ 1 (true/false refused, text such as "3" taken)
AtLeastOne = Annotated[int, _WHOLE, Field(ge=1)]
#: a whole number ≥ 0
Count = Annotated[int, _WHOLE, Field(ge=0)]
#: a whole number in [0, 65535]: a UDP port to listen on (0: any free one)
ListenPort = Annotated[int, _WHOLE, Field(ge=0, le=65535)]
#: a whole number in [1, 65535]: a UDP port to send to
Port = Annotated[int, _WHOLE, Field(ge=1, le=65535)]
#: a finite number > 0 (true/false refused, text such as "2.5" taken)
PositiveNumber = Annotated[float, _not_bool("number"), Field(gt=0, allow_inf_nan=False)]
#: a finite number given as one (an int or a numpy float taken; true/false and text refused)
StrictNumber = Annotated[float, Strict(), Field(allow_inf_nan=False)]


def _integral(value: Any) -> Any:
    """A numpy integer as the int it is (anything else as given: the strict check decides)."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return int(value)
    return value


#: a whole number given as one (an int or a numpy integer; true/false, floats and text refused)
WholeNumber = Annotated[int, BeforeValidator(_integral), Strict()]
#: true or false, given as one (text such as "no", and numbers, refused)
Flag = Annotated[bool, Strict()]


class Request(BaseModel):
    """A command's request: every field typed, checked once by :meth:`of`."""

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=True)

    def __init__(self, **fields: Any):
        """The request from keywords: its first error a :class:`FieldError`, as :meth:`of`'s."""
        try:
            super().__init__(**fields)
        except ValidationError as errors:
            raise field_error(errors, type(self)) from None

    @classmethod
    def of(cls, **fields: Any) -> Self:
        """The request, or the first error as one named field (:func:`field_error`): the
        keywords' constructor's, by name (a front end passes what it was handed)."""
        return cls(**fields)

    def model_copy(self, *, update: Mapping[str, Any] | None = None, deep: bool = False) -> Self:
        """A copy, with ``update``'s fields checked as :meth:`of` checks them (pydantic's own copy
        takes them unchecked: ``update={"rate_hz": -1}`` would make a request no front end can)."""
        copied = super().model_copy(deep=deep)
        if not update:
            return copied
        return type(self)(**(dict(copied) | dict(update)))


def as_path(value: object, field: str) -> Path:
    """A path a user gave (text or ``os.PathLike``), or a FieldError of ``field``."""
    if isinstance(value, (bytes, bytearray)) or not isinstance(value, (str, os.PathLike)):
        raise FieldError(field, "must be a path (text or a pathlib.Path)", value)
    if not os.fspath(value):  # Path("") is ".": an empty name is not the working directory
        raise FieldError(field, "must name a file or directory (it is empty)", value)
    return Path(value)


def path_or_none(field: str) -> Any:
    """A path field's validator: a path a user gave for ``field`` (text or a path), or None."""
    return BeforeValidator(lambda v: None if v is None else as_path(v, field))


#: an output directory a user names (text or a path), or None for the command's default
OutDir = Annotated[Path | None, path_or_none("out_dir")]


def real_number(value: Any, field: str, *, unit: str = "", key: str | None = None, positive: bool = False) -> float:
    """A finite number [``unit``] a user gave: a real number (numpy's too) or text as an option
    gives it ("7e-5"), > 0 if ``positive``; true/false refused.  Else a :class:`FieldError` of
    ``field`` (of its entry ``key``, for a mapping: ``fixed['km']``, ``--fix km``)."""
    shown = f" [{unit}]" if unit else ""
    refusal = FieldError(field, f"must be a finite number{' > 0' if positive else ''}{shown}", value, key=key)
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            raise FieldError(field, f"not a number{shown}", value, key=key) from None
    elif isinstance(value, numbers.Real) and not isinstance(value, bool):
        try:
            number = float(value)
        except OverflowError:  # a whole number beyond any float
            raise refusal from None
    else:
        raise refusal
    if not math.isfinite(number) or (positive and number <= 0):
        raise refusal
    return number


def names_list(value: Any, field: str, what: str) -> Any:
    """A list of names (``what``: "controllers"), as a list field takes it: text alone is
    refused (it would be read letter by letter), so is anything that is not a collection."""
    if isinstance(value, (str, bytes)):
        raise FieldError(field, f"must be a list of {what}: one goes in a list too", value)
    if not isinstance(value, Iterable):
        raise FieldError(field, f"must be a list of {what}", value)
    return value


class RunRequest(Request):
    """``maglev run`` / ``maglev.run``: the scenario, its run settings (``RunConfig``'s, checked
    by it), the controllers run beside it (``against``: names, ``module:attr`` or the refs of
    registered objects), and where the runs go (``write``: into ``out_dir``, or by default a
    fresh ``runs/run/<scenario>/<time>/``)."""

    scenario: str
    settings: dict[str, Any] = {}
    against: list[str] = []
    write: Flag = True
    out_dir: OutDir = None
    force: Flag = False
    progress: Flag = True

    @field_validator("against", mode="before")
    @classmethod
    def _against(cls, against: Any) -> Any:
        """A list of controllers (names, or objects registered and kept by identity, as refs)."""
        from maglev.sim.registry import as_ref

        return [as_ref(controller) for controller in names_list(against, "against", "controllers")]


class AnalyzeRequest(Request):
    """``maglev analyze`` / ``maglev.analyze``: the loop of ``settings``' controller linearised at
    ``gap_mm`` (None: the set-point); ``retune`` (EIMC only) adds the most stable K2 and λ;
    ``write``: analysis.json and the figures into ``out_dir`` (default a fresh ``runs/analyze/<time>/``)."""

    settings: dict[str, Any] = {}
    gap_mm: float | None = None
    retune: Flag = False
    write: Flag = True
    out_dir: OutDir = None
    force: Flag = False

    @field_validator("gap_mm", mode="before")
    @classmethod
    def _gap(cls, gap_mm: Any) -> Any:
        from maglev.sim.fields import GapMM

        return None if gap_mm is None else checked_field(GapMM, gap_mm, "gap_mm")


def design_rate(value: Any, field: str) -> float:
    """A control rate [Hz] to design at (``sim.build.design_rate_hz``), or a FieldError of ``field``."""
    from maglev.sim.build import design_rate_hz
    from maglev.sim.fields import Positive

    rate = checked_field(Positive, value, field)
    try:
        return design_rate_hz(rate)
    except ConfigError as error:  # the run configuration's own words: "rate_hz = 300.0: must be …"
        raise FieldError(field, str(error).partition(": ")[2] or str(error), value) from None
    except ValueError as error:
        raise FieldError(field, str(error), value) from None


#: what ``maglev design`` describes among the built-ins (any controller with ``describe()`` too)
DESIGNED = ("eimc", "piv", "lqr", "current")


class DesignRequest(Request):
    """``maglev design`` / ``maglev.design``: the gains ``which`` (eimc, piv, lqr, current, or any
    controller with ``describe()``) designs at ``rate_hz``, with its own ``params``."""

    which: str = "eimc"
    rate_hz: float = 1000.0
    params: dict[str, Any] = {}

    @field_validator("rate_hz", mode="before")
    @classmethod
    def _rate(cls, rate_hz: Any) -> float:
        return design_rate(rate_hz, "rate_hz")


class LinearizeRequest(Request):
    """``maglev linearize`` / ``maglev.linearize``: the twin linearised at ``gap_mm``; ``chain``:
    the current-command → gap model a controller drives, at ``rate_hz``."""

    gap_mm: float = 6.0
    chain: Flag = False
    rate_hz: float = 1000.0
    #: the plant's constants and terms of its ladder, as run settings (``{"force_gap_offset_mm": 0.3}``)
    plant: dict[str, Any] = {}

    @field_validator("plant", mode="before")
    @classmethod
    def _plant(cls, plant: Any) -> Any:
        from maglev.sim.config import PLANT_FIELDS

        if not isinstance(plant, Mapping):
            raise FieldError("plant", "must be a mapping of the plant's settings to their values", plant)
        unknown = sorted(set(plant) - set(PLANT_FIELDS))
        if unknown:
            raise FieldError(
                "plant", f"{unknown[0]!r} is not a constant of the plant; allowed: {', '.join(PLANT_FIELDS)}"
            )
        from maglev.sim.config import RunConfig

        RunConfig().with_overrides(plant)  # each value as a run checks it (its ConfigError names the setting)
        return dict(plant)

    @field_validator("gap_mm", mode="before")
    @classmethod
    def _gap(cls, gap_mm: Any) -> float:
        from maglev.sim.fields import GapMM

        gap: float = checked_field(GapMM, gap_mm, "gap_mm")
        return gap

    @field_validator("rate_hz", mode="before")
    @classmethod
    def _rate(cls, rate_hz: Any, info: ValidationInfo) -> Any:
        return design_rate(rate_hz, "rate_hz") if info.data.get("chain") else rate_hz


class ReportRequest(Request):
    """``maglev report`` / ``maglev.report.write_report``: every scenario, the paper's claims and
    the figures, into ``out_dir`` (default a fresh ``runs/report/<time>/``), all or nothing;
    ``quick``: short runs; ``controllers``: added to every comparison (names or ``module:attr``,
    each resolved here, before a directory is claimed; repeats dropped)."""

    out_dir: OutDir = None
    force: Flag = False
    quick: Flag = False
    progress: Flag = True
    controllers: tuple[str, ...] = ()

    @field_validator("controllers", mode="before")
    @classmethod
    def _controllers(cls, controllers: Any) -> tuple[str, ...]:
        from maglev.sim.registry import resolve

        names = tuple(dict.fromkeys(names_list(controllers, "controllers", "controllers")))
        for name in names:
            resolve(name)  # a bad name: its ConfigError names it
        return names


def field_error(errors: ValidationError, model: type[BaseModel] | None = None) -> ConfigError:
    """Pydantic's first error as a :class:`FieldError`: one a validator raised (a FieldError or
    the run settings' ConfigError, which names its own setting) as it is, else the field (its
    first location), the value and pydantic's reason; an unknown field with ``model``'s fields."""
    first = errors.errors()[0]
    raised = (first.get("ctx") or {}).get("error")
    if isinstance(raised, ConfigError):
        return raised
    where = first["loc"]
    field = str(where[0]) if where else "request"
    if first["type"] == "extra_forbidden":
        allowed = f"; allowed: {', '.join(model.model_fields)}" if model is not None else ""
        return FieldError(field, literal(f"no such option{allowed}"))
    inner = "".join(f"[{k!r}]" for k in where[1:])
    return FieldError(field, literal(f"{inner + ': ' if inner else ''}{_reason(first)}"), first.get("input", _UNSET))


def _reason(error: Any) -> str:
    """What pydantic says is allowed, as the run settings say it ("must be ≥ 1")."""
    from maglev.sim.fields import _ALLOWED

    ctx = {k: f"{v:g}" if isinstance(v, float) else v for k, v in (error.get("ctx") or {}).items()}
    if error["type"] in _ALLOWED:
        return _ALLOWED[error["type"]].format(**ctx)
    reason = str(error["msg"]).removeprefix("Value error, ")
    if error["type"] != "value_error" or reason.startswith("must"):  # a validator's own "must …" as it is
        return reason
    return "must be " + reason[:1].lower() + reason[1:]


def checked_field(annotation: Any, value: Any, field: str) -> Any:
    """One value (typed, or text as an option gives it) as ``annotation`` declares it, or a
    :class:`FieldError` of ``field``: for a command's option that is not part of a request yet."""
    adapter = TypeAdapter(annotation)
    try:
        return adapter.validate_strings(value) if isinstance(value, str) else adapter.validate_python(value)
    except ValidationError as errors:
        raise FieldError(field, _reason(errors.errors()[0]), value) from None
