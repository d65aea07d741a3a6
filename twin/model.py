"""Load the MJCF model, optionally with some physical constants written into it.

The constants stay in the MJCF (one source of truth).  ``load_model(km=7e-5)`` writes a new
value into the model's spec before compiling, so a parameter sweep changes the model itself,
never a Python copy that could drift from it.
"""

from __future__ import annotations

from pathlib import Path

import mujoco

from maglev.twin.params import BALL_GEOM, PLUGIN_INSTANCE, PLUGIN_KEYS

MODEL_PATH = Path(__file__).resolve().parent.parent / "models" / "maglev.xml"

#: The constants ``load_model`` can override, with their units.
OVERRIDABLE = {
    "mass_kg": "kg",
    "km": "N·m²/A²",
    "inductance_H": "H",
    "coil_resistance_ohm": "Ω",
    "sense_resistance_ohm": "Ω",
    "min_gap_m": "m",
    "timestep_s": "s",
}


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
        if not (isinstance(value, (int, float)) and value > 0):
            raise ValueError(f"load_model: {name} = {value!r} {OVERRIDABLE[name]}: must be a number > 0")
    spec = mujoco.MjSpec.from_file(str(path))
    config = None
    for plugin in spec.plugins:
        if plugin.name == PLUGIN_INSTANCE:
            config = dict(plugin.config)
            for name, key in PLUGIN_KEYS.items():
                if name in overrides:
                    config[key] = repr(float(overrides[name]))
            plugin.config = config
    if config is None:
        raise ValueError(f"load_model: {path} has no plugin instance named {PLUGIN_INSTANCE!r}")
    if "mass_kg" in overrides:
        spec.geom(BALL_GEOM).mass = float(overrides["mass_kg"])
    if "timestep_s" in overrides:
        spec.option.timestep = float(overrides["timestep_s"])
    return spec
