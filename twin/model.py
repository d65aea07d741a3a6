"""Load the MJCF model, optionally with some physical constants written into it.

The constants stay in the MJCF (one source of truth).  ``load_model(km=7e-5)`` writes a new
value into the model's spec before compiling, so a parameter sweep changes the model itself,
never a Python copy that could drift from it.  The ladder's terms (``twin.quantities``) are
written the same way: ``load_model(force_gap_offset_mm=0.3)``.
"""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco

from maglev.twin.params import MODEL_PATH, PLUGIN_INSTANCE
from maglev.twin.quantities import select

__all__ = ["MODEL_PATH", "OVERRIDABLE", "load_model"]

#: The constants ``load_model`` can override (``twin.quantities``' rows held in the model), with their units.
OVERRIDABLE = {q.name: q.unit for q in select(in_model=True)}
_ROWS = {q.name: q for q in select(in_model=True)}


def load_model(path: Path | str = MODEL_PATH, /, **overrides: float) -> mujoco.MjModel:
    """Compile the MAGLEV model, with ``overrides`` (names from ``OVERRIDABLE``) written in."""
    if not overrides:
        return mujoco.MjModel.from_xml_path(str(path))
    return model_spec(path, **overrides).compile()


def model_spec(path: Path | str = MODEL_PATH, /, **overrides: float) -> mujoco.MjSpec:
    """The MAGLEV model's spec, uncompiled, with ``overrides`` (names from ``OVERRIDABLE``) written in."""
    unknown = sorted(set(overrides) - set(OVERRIDABLE))
    if unknown:
        raise ValueError(f"load_model: unknown parameter(s) {unknown}; allowed: {sorted(OVERRIDABLE)}")
    for name, value in overrides.items():
        row = _ROWS[name]
        if row.bounds is None and not (isinstance(value, (int, float)) and value > 0):
            raise ValueError(f"load_model: {name} = {value!r} {OVERRIDABLE[name]}: must be a number > 0")
        if row.bounds is not None and not (isinstance(value, (int, float)) and row.allows(value)):
            raise ValueError(
                f"load_model: {name} = {value!r} {OVERRIDABLE[name]}: must be within [{row.low:g}, {row.high:g}]"
            )
    spec = _parsed(str(path), *_stamp(path)).copy()
    if not any(plugin.name == PLUGIN_INSTANCE for plugin in spec.plugins):
        raise ValueError(f"load_model: {path} has no plugin instance named {PLUGIN_INSTANCE!r}")
    for name, value in overrides.items():
        _ROWS[name].write(spec, value)
    return spec


def _stamp(path: Path | str) -> tuple[int, int]:
    """(modification time [ns], size [bytes]): a file edited since it was parsed is parsed again."""
    stat = Path(path).stat()
    return stat.st_mtime_ns, stat.st_size


@functools.lru_cache(maxsize=8)
def _parsed(path: str, mtime_ns: int, size: int) -> mujoco.MjSpec:
    """The file's spec, parsed once (0.5 ms) and copied for each use (25 µs): a batch of N
    members writes its constants into N copies."""
    return mujoco.MjSpec.from_file(path)
