"""Axis labels with units, derived from the settings' own declarations: ``c_rad_s`` → "c [rad/s]".

A setting's unit is the ``[unit]`` its field's description declares (``RunConfig``'s fields, or
the parameter schema of a controller in the sweep); its quantity is its name less the unit's
suffix, which spells each of the unit's factors as one word (``rad_s`` for rad/s, ``mm_per_V``
for mm/V).  A key with no declaration (a scenario's metric) is read with the suffixes the
declarations use: ``tracking_rms_error_mm`` → "tracking rms error [mm]".
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterable

from pydantic.fields import FieldInfo

from maglev.sim import registry
from maglev.sim.config import ALIASES, CONTROLLER_PREFIX, RunConfig
from maglev.sim.errors import ConfigError

_UNIT = re.compile(r"\[([^\]]+)\]")
_FACTORS = re.compile(r"[/·*]")
#: the word that joins a unit's factors in a name (``mm_per_V``) and is no factor itself
PER = "per"


def _field(name: str, controllers: Iterable[str]) -> FieldInfo | None:
    """The declaration of setting ``name``: a RunConfig field, or a parameter of one of ``controllers``."""
    if name.startswith(CONTROLLER_PREFIX):
        key = name[len(CONTROLLER_PREFIX) :]
        for ref in controllers:
            try:
                spec = registry.resolve(ref)
            except ConfigError:
                continue
            if spec.accepts(key):
                return spec.params.model_fields[key]
        return None
    return RunConfig.model_fields.get(name)


def _declared_unit(field: FieldInfo | None) -> str | None:
    match = _UNIT.search(field.description or "") if field is not None else None
    return match.group(1).strip() if match else None


def _split(name: str, unit: str) -> tuple[str, str] | None:
    """(quantity, suffix) when ``name`` ends in as many words as ``unit`` has factors (``per``
    between them not counted) and has a word before them; else None (``km`` [N·m²/A²])."""
    words = name.split("_")
    factors = len([f for f in _FACTORS.split(unit) if f.strip()])
    taken, i = 0, len(words)
    while i > 1 and taken < factors:
        i -= 1
        if words[i] != PER:
            taken += 1
    if taken < factors or i < 1 or words[i - 1] == PER:
        return None
    return "_".join(words[:i]), "_".join(words[i:])


@functools.lru_cache(maxsize=1)
def _suffixes() -> dict[str, str]:
    """Every unit suffix the declarations spell, with its unit: {"mm_s": "mm/s", "hz": "Hz", …}."""
    fields = list(RunConfig.model_fields.items())
    for ref in registry.BUILTIN:
        fields += list(registry.resolve(ref).params.model_fields.items())
    out: dict[str, str] = {}
    for name, field in fields:
        unit = _declared_unit(field)
        split = _split(name, unit) if unit else None
        if unit and split:
            out.setdefault(split[1], unit)
    return out


def quantity_and_unit(key: str, controllers: Iterable[str] = ()) -> tuple[str, str | None]:
    """(the quantity's words, its unit or None) of a setting or metric ``key``."""
    name = ALIASES.get(key, key)
    unit = _declared_unit(_field(name, tuple(controllers)))
    bare = name[len(CONTROLLER_PREFIX) :] if name.startswith(CONTROLLER_PREFIX) else name
    if unit is not None:
        split = _split(bare, unit)
        return (split[0] if split else bare).replace("_", " "), unit
    words = bare.split("_")
    for i in range(1, len(words)):  # the longest suffix a declaration spells
        suffix = "_".join(words[i:])
        if suffix in _suffixes():
            return " ".join(words[:i]), _suffixes()[suffix]
    return bare.replace("_", " "), None


def axis_label(key: str, controllers: Iterable[str] = ()) -> str:
    """``quantity [unit]`` (the quantity alone when it has none)."""
    quantity, unit = quantity_and_unit(key, controllers)
    return f"{quantity} [{unit}]" if unit else quantity


def unit_text(key: str, controllers: Iterable[str] = ()) -> str:
    """`` unit`` to follow a number (empty when it has none)."""
    unit = quantity_and_unit(key, controllers)[1]
    return f" {unit}" if unit else ""
