"""The plant's quantities: one row each, from which every list of them is derived.

A row names a constant of the plant or its sensor, its unit (the name carries it too), where
its nominal value lives, the range a run may set it in, and whether calibration fits it and
randomisation draws it.  The nominal value is read from ``models/maglev.xml`` by name
(``Quantity.read``), or, for the position sensor, from ``twin.sensor.SensorParams``' defaults:
never a copy.  Derived from ``QUANTITIES``:

    twin.model.OVERRIDABLE                 the rows held in the model  (load_model's keywords)
    sim.config.RunConfig's plant fields    the rows with run_setting
    maglev.calibrate.constants.QUANTITIES  the rows with fittable (and the loop's delay_ms)
    maglev.gym.options.PLANT_FRACTIONS     the rows with randomisable
    maglev.report.measure.MISMATCH         the rows with randomisable, ± their spread

so adding a constant is one row here (``tests/test_quantities.py`` checks every consumer).

The ladder (``docs/plant.md``): the terms beyond the ideal plant, each a row with its unit and
bounds, off at its nominal value (0, or the exponent's 2), so that the model as it stands is the
ideal plant bit for bit.  An eddy lag needs the coil actuator's second activation: writing a
positive ``eddy_time_constant_ms`` also sets its actdim to 2.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass

import mujoco

from maglev.twin.params import (
    BALL_BODY,
    BALL_GEOM,
    COIL_ACTUATOR,
    MODEL_PATH,
    PLUGIN_INSTANCE,
    PLUGIN_KEYS,
    plugin_config,
)
from maglev.twin.sensor import SensorParams


class Where(enum.Enum):
    """Where a quantity's value lives."""

    PLUGIN = "plugin"  # a <config> key of the electromagnet plugin instance
    BALL_MASS = "ball mass"  # the ball geom's mass
    TIMESTEP = "timestep"  # <option timestep>
    SENSOR = "sensor"  # a field of twin.sensor.SensorParams (not in the model)


#: A plant constant of a run may differ from the model's by at most this factor (no MAGLEV's
#: ball weighs 100 times another's; MuJoCo itself refuses a mass below 1e-15 kg).
RANGE_FACTOR = 100.0


@dataclass(frozen=True)
class Quantity:
    """One constant of the plant or its sensor.

    Attributes
    ----------
    name : its name everywhere (run settings, ``load_model`` keywords, ``calibrated.toml``), unit last.
    unit : the unit of its value under that name.
    description : what it is, with its symbol.
    where : where its nominal value lives (``location`` says it in words).
    key : the name it has there: the plugin's <config> key, the ``SensorParams`` field ("" otherwise).
    si_per_unit : SI value of one unit (1e-3 for a quantity in mm).
    bounds : (low, high) in ``unit``; None: within ``RANGE_FACTOR`` of the nominal value.
    fittable : ``maglev calibrate`` can fit it.
    randomisable : environment randomisation and the report's mismatch draws vary it.
    spread : the default relative spread of a draw, ± spread·nominal (0 if not randomisable).
    run_setting : a field of the run configuration (``sim.config.RunConfig``).
    ladder : a term beyond the ideal plant, off at its nominal value (``docs/plant.md``).
    fit_step : the forward-difference step of a ladder term's Jacobian column in calibration [unit].
    """

    name: str
    unit: str
    description: str
    where: Where
    key: str = ""
    si_per_unit: float = 1.0
    bounds: tuple[float, float] | None = None
    fittable: bool = False
    randomisable: bool = False
    spread: float = 0.0
    run_setting: bool = False
    ladder: bool = False
    fit_step: float = 0.0

    @property
    def in_model(self) -> bool:
        """Held in the MJCF (``twin.load_model`` writes it), rather than in the sensor's settings."""
        return self.where is not Where.SENSOR

    @property
    def location(self) -> str:
        """Where the nominal value is, in words."""
        return {
            Where.PLUGIN: f'models/maglev.xml: plugin instance "{PLUGIN_INSTANCE}", <config key="{self.key}">',
            Where.BALL_MASS: f'models/maglev.xml: geom "{BALL_GEOM}" mass',
            Where.TIMESTEP: "models/maglev.xml: <option timestep>",
            Where.SENSOR: f"twin.sensor.SensorParams.{self.key} (default)",
        }[self.where]

    def read(self, model: mujoco.MjModel) -> float:
        """Its value in a compiled model [unit]; the sensor's default for a sensor quantity."""
        if self.where is Where.PLUGIN:
            value = plugin_config(model)[self.key]
        elif self.where is Where.BALL_MASS:
            value = float(model.body(BALL_BODY).mass[0])
        elif self.where is Where.TIMESTEP:
            value = float(model.opt.timestep)
        else:
            value = float(getattr(SensorParams(), self.key))
        return value * (1 / self.si_per_unit)  # × 1e3, not ÷ 1e-3: the run settings' defaults, to the bit

    def write(self, spec: mujoco.MjSpec, value: float) -> None:
        """Write ``value`` [unit] into a model's spec, before it is compiled."""
        si = float(value) * self.si_per_unit
        if self.where is Where.PLUGIN:
            for plugin in spec.plugins:
                if plugin.name == PLUGIN_INSTANCE:
                    plugin.config = dict(plugin.config) | {self.key: repr(si)}
                    if self.key == PLUGIN_KEYS["eddy_time_constant_s"] and si > 0:
                        spec.actuator(COIL_ACTUATOR).actdim = 2  # the lag's state (the plugin's header)
                    return
            raise ValueError(f"the model has no plugin instance named {PLUGIN_INSTANCE!r}")
        if self.where is Where.BALL_MASS:
            spec.geom(BALL_GEOM).mass = si
        elif self.where is Where.TIMESTEP:
            spec.option.timestep = si
        else:
            raise ValueError(f"{self.name} is the sensor's, not the model's: it is not written into the MJCF")

    @property
    def nominal(self) -> float:
        """Its value in the unmodified ``models/maglev.xml`` (or the sensor's default) [unit]."""
        return _nominal(self.name)

    @property
    def low(self) -> float:
        """The smallest value a run may set [unit]."""
        return self.bounds[0] if self.bounds is not None else self.nominal / RANGE_FACTOR

    @property
    def high(self) -> float:
        """The largest value a run may set [unit]."""
        return self.bounds[1] if self.bounds is not None else self.nominal * RANGE_FACTOR

    def allows(self, value: float) -> bool:
        return self.low <= value <= self.high


def _plugin(name: str, unit: str, description: str, **flags) -> Quantity:
    return Quantity(name, unit, description, Where.PLUGIN, key=PLUGIN_KEYS[name], **flags)


def _term(name: str, field: str, unit: str, si_per_unit: float, description: str, bounds, **flags) -> Quantity:
    """A ladder term of the plugin: ``field`` is PlantParams' (and PLUGIN_KEYS') name, in SI."""
    return Quantity(
        name,
        unit,
        description,
        Where.PLUGIN,
        key=PLUGIN_KEYS[field],
        si_per_unit=si_per_unit,
        bounds=bounds,
        run_setting=True,
        ladder=True,
        **flags,
    )


#: Every quantity, in the order lists of them are shown and drawn.
QUANTITIES: tuple[Quantity, ...] = (
    Quantity(
        "mass_kg",
        "kg",
        "ball mass M_b",
        Where.BALL_MASS,
        fittable=True,
        randomisable=True,
        spread=0.10,
        run_setting=True,
    ),
    _plugin("km", "N·m²/A²", "force constant K_m", fittable=True, randomisable=True, spread=0.10, run_setting=True),
    _plugin(
        "coil_resistance_ohm",
        "Ω",
        "coil resistance R_c",
        fittable=True,
        randomisable=True,
        spread=0.20,
        run_setting=True,
    ),
    _plugin(
        "inductance_H", "H", "coil inductance L_c", fittable=True, randomisable=True, spread=0.20, run_setting=True
    ),
    _plugin("sense_resistance_ohm", "Ω", "current-sense resistance R_s, in series with the coil"),
    _plugin("min_gap_m", "m", "the gap below which the force law is held at its value there"),
    Quantity("timestep_s", "s", "the physics step h", Where.TIMESTEP),
    Quantity(
        "sensor_gain_mm_per_V",
        "mm/V",
        "position sensor's gain K_s",
        Where.SENSOR,
        key="sensitivity_m_per_V",
        si_per_unit=1e-3,
        fittable=True,
        run_setting=True,
    ),
    Quantity(
        "sensor_offset_mm",
        "mm",
        "position sensor's offset x_o, as gap",
        Where.SENSOR,
        key="offset_m",
        si_per_unit=1e-3,
        bounds=(-5.0, 5.0),
        fittable=True,
        run_setting=True,
    ),
    # ---- the ladder: terms beyond the ideal plant, each off at its nominal value ---------------
    _term(
        "force_gap_offset_mm",
        "force_gap_offset_m",
        "mm",
        1e-3,
        "force law's gap offset x_0, F ∝ 1/(x_b + x_0)²",
        (-0.4, 5.0),
        fittable=True,
        fit_step=1e-4,
    ),
    _term(
        "force_exponent",
        "force_exponent",
        "1",
        1.0,
        "force law's exponent n, F ∝ (x_r/x_b)^(n − 2)/x_b² (K_m holds at x_r)",
        (1.0, 4.0),
        fittable=True,
        fit_step=1e-5,
    ),
    _plugin("force_reference_gap_m", "m", "the gap x_r at which K_m holds when the force's exponent is not 2"),
    _term(
        "km_saturation_per_A2",
        "km_saturation_per_A2",
        "1/A²",
        1.0,
        "saturation β of the force constant, K_m(I) = K_m/(1 + β·I²)",
        (0.0, 1.0),
        fittable=True,
        fit_step=1e-5,
    ),
    _term(
        "inductance_gap_H",
        "inductance_gap_H",
        "H",
        1.0,
        "gap-dependent inductance L_1, L(x) = L_c + L_1/(1 + x_b/a), with its motional back-EMF I·L'(x)·ẋ_b",
        (0.0, 1.0),
        fittable=True,
        fit_step=1e-5,
    ),
    _term(
        "inductance_gap_length_mm",
        "inductance_gap_length_m",
        "mm",
        1e-3,
        "length a of the gap-dependent inductance L(x) = L_c + L_1/(1 + x_b/a)",
        (0.5, 50.0),
    ),
    _term(
        "eddy_time_constant_ms",
        "eddy_time_constant_s",
        "ms",
        1e-3,
        "eddy-current lag τ_e of the force behind the coil current, τ_e·dI_f/dt = I − I_f",
        (0.0, 50.0),
    ),
    _term(
        "coil_resistance_drift_ohm_per_s",
        "coil_resistance_drift_ohm_per_s",
        "Ω/s",
        1.0,
        "drift Ṙ_c of the coil resistance as it warms, R_c + Ṙ_c·t",
        (-1.0, 1.0),
        fittable=True,
        fit_step=1e-5,
    ),
    Quantity(
        "sensor_quadratic_per_mm",
        "1/mm",
        "position sensor's quadratic term c, V = (u + c·u²)/K_s, u = T_b − x_b − x_o",
        Where.SENSOR,
        key="quadratic_per_m",
        si_per_unit=1e3,
        bounds=(-0.02, 0.02),
        fittable=True,
        run_setting=True,
        ladder=True,
    ),
)

_BY_NAME = {q.name: q for q in QUANTITIES}


def quantity(name: str) -> Quantity:
    """The row named ``name``; a ValueError naming the allowed names otherwise."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ValueError(f"unknown quantity {name!r}; allowed: {', '.join(_BY_NAME)}") from None


def select(**flags: object) -> tuple[Quantity, ...]:
    """The rows whose attributes have the given values (``select(randomisable=True)``)."""
    return tuple(q for q in QUANTITIES if all(getattr(q, k) == v for k, v in flags.items()))


def fraction_field(q: Quantity) -> str:
    """The name of a randomisation's ± fraction for ``q``: its name without the unit, and
    ``_fraction`` (mass_kg: mass_fraction; km has no unit in its name)."""
    stem = q.name.removesuffix("_" + _UNIT_SUFFIXES.get(q.unit, "")) if q.unit in _UNIT_SUFFIXES else q.name
    return f"{stem}_fraction"


# the unit as the names spell it
_UNIT_SUFFIXES = {
    "kg": "kg",
    "Ω": "ohm",
    "H": "H",
    "m": "m",
    "s": "s",
    "mm": "mm",
    "mm/V": "mm_per_V",
    "ms": "ms",
    "1/A²": "per_A2",
    "Ω/s": "ohm_per_s",
    "1/mm": "per_mm",
}


@functools.cache
def _nominal(name: str) -> float:
    return _BY_NAME[name].read(_nominal_model())


@functools.cache
def _nominal_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(MODEL_PATH))
