"""Declared field types shared by the run configuration and the controllers' parameters.

Each field's type, unit, range and choices are declared once, as pydantic annotations; the
checks that need the plant read it from the model (the travel, the physics step), never from
a copy of its numbers.
"""

from __future__ import annotations

import functools
import math
import typing
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from maglev.sim.errors import ConfigError

if typing.TYPE_CHECKING:
    from maglev.twin.params import PlantParams

#: Every settings model: immutable, no unknown keys, typed values as given (text goes through
#: ``validate_strings``), no inf or NaN.
SETTINGS_CONFIG = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)

#: The largest added or modelled transport delay [ms]: 100 ms is 5.7 times the ball's unstable
#: time constant at 6 mm (17.5 ms), far beyond what any controller can hold, and bounds every
#: delay line and every linear model built from a delay (100 states at 1 kHz).
MAX_DELAY_MS = 100.0


#: A delay within this many control periods of a whole number of them is that whole number
#: (the round-off of ms·1e-3·Hz or s/T; far below any delay the loop can tell apart).
DELAY_TOLERANCE_SAMPLES = 1e-9


def delay_samples(delay_s: float, period_s: float) -> int:
    """n_d = ⌊τ/T + 1e-9⌋: the whole control periods T within a transport delay τ (the one rule:
    a delay of a whole number of periods, to round-off, is that number; a bound that is not,
    the most periods within it)."""
    return math.floor(delay_s / period_s + DELAY_TOLERANCE_SAMPLES)


def whole_samples(delay_s: float, period_s: float) -> bool:
    """τ is a whole number of control periods T, to round-off."""
    return abs(delay_s / period_s - delay_samples(delay_s, period_s)) <= DELAY_TOLERANCE_SAMPLES


@functools.lru_cache(maxsize=1)
def nominal_params() -> PlantParams:
    """The constants of the unmodified ``models/maglev.xml``.  (The model, and MuJoCo with it,
    is imported only by the checks that read it: ``maglev serve`` checks its socket's options
    with these types before it binds.)"""
    from maglev.twin import PlantParams, load_model

    return PlantParams.from_model(load_model())


@functools.lru_cache(maxsize=1)
def physics_step_s() -> float:
    """The timestep of ``models/maglev.xml`` (read from the model: its one source)."""
    from maglev.twin import load_model

    return float(load_model().opt.timestep)


def travel_mm() -> float:
    """T_b, the gap with the ball on the post [mm], read from the model."""
    return nominal_params().travel_m * 1e3


def _within_travel(gap_mm: float) -> float:
    """Above the plugin's ``min_gap`` (below it the force is held constant: no design, no
    equilibrium) and at most the travel."""
    low = nominal_params().min_gap_m * 1e3
    if not low < gap_mm <= travel_mm():
        raise ValueError(f"must be in ({low:g}, {travel_mm():g}] mm: above the force law's min_gap, within the travel")
    return gap_mm


#: A gap between the magnet face and the post [mm], where the force law holds.
GapMM = Annotated[float, Field(gt=0), AfterValidator(_within_travel)]
#: A transport delay [ms], bounded by ``MAX_DELAY_MS``.
DelayMS = Annotated[float, Field(ge=0, le=MAX_DELAY_MS)]
#: A positive number.
Positive = Annotated[float, Field(gt=0)]
#: A number ≥ 0.
NonNegative = Annotated[float, Field(ge=0)]


def parse_text(model: type[BaseModel], key: str, text: str, prefix: str = ""):
    """``--set key=text``: the text as ``model``'s field ``key`` declares it (its type and its
    range), or a ConfigError naming ``prefix + key``.  ``none`` (or nothing) is None where the
    field allows None."""
    field = model.model_fields[key]
    stripped = text.strip()
    if stripped.lower() in ("none", "") and _admits_none(field.annotation):
        return None
    try:  # the field's type with its constraints (Annotated[annotation, *metadata])
        return TypeAdapter(field.rebuild_annotation()).validate_strings(stripped)
    except ValidationError as error:
        raise config_error(error, name=prefix + key) from None


def _admits_none(annotation) -> bool:
    return type(None) in typing.get_args(annotation)


def config_error(
    error: ValidationError,
    name: str | None = None,
    prefix: str = "",
    allowed: list[str] | None = None,
    unknown: str = "unknown setting",
) -> ConfigError:
    """A pydantic error as one line per problem: ``field = value: what is allowed``.

    ``name`` replaces the field's location (a single value parsed alone); ``prefix`` goes
    before it (``controller.``); ``allowed`` lists the keys an unknown key could have been, and
    ``unknown`` says what it is not.
    """
    lines = []
    for item in error.errors(include_url=False):
        field = name or prefix + ".".join(str(part) for part in item["loc"])
        ctx = {k: f"{v:g}" if isinstance(v, float) else v for k, v in item.get("ctx", {}).items()}
        if item["type"] == "value_error":  # our own validators: "must …", or a whole sentence naming the field
            message = str(item["ctx"]["error"])
            if not message.startswith("must"):
                lines.append(message)
                continue
        elif item["type"] == "extra_forbidden":
            message = unknown + (f"; allowed: {', '.join(allowed)}" if allowed else "")
        else:
            message = _ALLOWED.get(item["type"], item["msg"]).format(**ctx)
        lines.append(f"{field} = {item['input']!r}: {message}")
    return ConfigError("; ".join(lines))


# pydantic's messages, in the form "must be …"
_ALLOWED = {
    "greater_than": "must be > {gt}",
    "greater_than_equal": "must be ≥ {ge}",
    "less_than": "must be < {lt}",
    "less_than_equal": "must be ≤ {le}",
    "literal_error": "must be one of {expected}",
    "float_type": "must be a number",
    "float_parsing": "must be a number",
    "finite_number": "must be a finite number",
    "int_type": "must be a whole number",
    "int_parsing": "must be a whole number",
    "int_from_float": "must be a whole number",
    "bool_type": "must be true or false",
    "bool_parsing": "must be true or false",
    "string_type": "must be text",
    "dict_type": "must be a table of settings",
}


def checked(annotation, value, name: str):
    """``value`` (typed or text) as ``annotation`` declares it, or a ConfigError naming ``name``:
    for a command-line option that is not a run setting (``--gap-mm``)."""
    adapter = TypeAdapter(annotation)
    try:
        return adapter.validate_strings(value) if isinstance(value, str) else adapter.validate_python(value)
    except ValidationError as error:
        raise config_error(error, name=name) from None
