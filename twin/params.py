"""The plant's physical parameters, read back from the MJCF model (their one source of truth).

Quanser's values (``config_maglev.m``) live in ``models/maglev.xml``.  The paper's Table 1 has
typos that this twin corrects:

- K_m is 6.5308e-5 N·m²/A², not "0.653 µN·m²/A²": only the former gives the paper's own
  gain K = 0.007 m/A (eq. 32).
- The ball's radius is 12.7 mm (a 1-inch ball), not 0.127 mm.
- T_b, the travel, is 14 mm (the gap with the ball on the post); the 9 mm Table 1 prints is
  the usual set-point.
- The amplifier's rail is ±24 V; the "±10 V at 3 A" of section 6 is the DAQ's analogue range.

Linearised about (x_b0, I_c0) (paper eq. 31, signs from first principles):

    Δx_b/ΔI = −K_b·ω_b²/(s² − ω_b²),  K_b = x_b0/I_c0 = √(K_m/(2·M_b·g)),  ω_b = √(2g/x_b0)

The ladder (``docs/plant.md``): the plugin's optional terms beyond that ideal law, each off at
its default (``LADDER_DEFAULTS``), read back here too.  With them the force is

    F = K_m·I²/((1 + β·I²)·2·x_e²)·(x_r/x_e)^(n − 2),   x_e = max(x_b + x_0, x_min),

so the holding current is I_c0 = √(M·g/(K_m·h − M·g·β)), h = (x_r/x_e)^(n − 2)/(2·x_e²), and
the ball's poles ±√(n·g/x_e) (the ideal law's √(2g/x_b0) when x_0 = 0 and n = 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import mujoco

#: The ball is on the post when its gap is within this of the travel [m] (the contact
#: lets it sink 2 µm into the post at rest).
POST_TOLERANCE_M = 1e-5

#: The MAGLEV model, whose constants this module reads back.
MODEL_PATH = Path(__file__).resolve().parent.parent / "models" / "maglev.xml"

# Names in models/maglev.xml, read by the twin (one place for them).
BALL_BODY = "ball"
BALL_GEOM = "ball"
GAP_JOINT = "gap"
COIL_ACTUATOR = "coil"
CORE_GEOM = "core"
COIL_GEOM = "coil"
POST_GEOM = "post"
PLUGIN_INSTANCE = "electromagnet"
#: PlantParams' field → the plugin's <config> key, in the order the plugin registers its
#: attributes (``plugin_config`` reads them in that order): the five it needs, then the ladder.
PLUGIN_KEYS = {
    "km": "Km",
    "inductance_H": "L",
    "coil_resistance_ohm": "Rc",
    "sense_resistance_ohm": "Rs",
    "min_gap_m": "min_gap",
    "force_gap_offset_m": "x0",
    "force_exponent": "exponent",
    "force_reference_gap_m": "ref_gap",
    "km_saturation_per_A2": "Km_sat",
    "inductance_gap_H": "L1",
    "inductance_gap_length_m": "L_gap",
    "eddy_time_constant_s": "eddy_tau",
    "coil_resistance_drift_ohm_per_s": "Rc_drift",
}
#: The ladder's terms (PlantParams' fields) at their defaults, the plugin's: each off (the ideal plant).
LADDER_DEFAULTS = {
    "force_gap_offset_m": 0.0,
    "force_exponent": 2.0,
    "force_reference_gap_m": 0.009,
    "km_saturation_per_A2": 0.0,
    "inductance_gap_H": 0.0,
    "inductance_gap_length_m": 0.005,
    "eddy_time_constant_s": 0.0,
    "coil_resistance_drift_ohm_per_s": 0.0,
}
#: The ladder's terms that may be zero or negative (the others must be > 0).
_SIGNED = (
    "force_gap_offset_m",
    "km_saturation_per_A2",
    "inductance_gap_H",
    "eddy_time_constant_s",
    "coil_resistance_drift_ohm_per_s",
)


@dataclass(frozen=True)
class PlantParams:
    """Physical constants of the MAGLEV, SI units.

    Attributes
    ----------
    mass_kg : ball mass M_b.
    radius_m : ball radius r_b.
    km : force constant K_m [N·m²/A²] of F = K_m·I²/(2·x_b²) (paper eq. 27).
    inductance_H : coil inductance L_c.
    coil_resistance_ohm : coil resistance R_c.
    sense_resistance_ohm : current-sense resistor R_s, in series with the coil.
    gravity_m_s2 : g.
    travel_m : T_b, the gap with the ball resting on the post.
    min_gap_m : below this gap the plugin holds the force at its value here.
    voltage_limit_V : the amplifier's rail (the coil actuator's ctrlrange).

    The ladder (each off at its default, ``LADDER_DEFAULTS``): ``force_gap_offset_m`` x_0,
    ``force_exponent`` n, ``force_reference_gap_m`` x_r (where K_m holds when n ≠ 2),
    ``km_saturation_per_A2`` β, ``inductance_gap_H`` L_1 and ``inductance_gap_length_m`` a of
    L(x) = L_c + L_1/(1 + x/a), ``eddy_time_constant_s`` τ_e, ``coil_resistance_drift_ohm_per_s`` Ṙ_c.
    """

    mass_kg: float
    radius_m: float
    km: float
    inductance_H: float
    coil_resistance_ohm: float
    sense_resistance_ohm: float
    gravity_m_s2: float
    travel_m: float
    min_gap_m: float
    voltage_limit_V: float
    force_gap_offset_m: float = LADDER_DEFAULTS["force_gap_offset_m"]
    force_exponent: float = LADDER_DEFAULTS["force_exponent"]
    force_reference_gap_m: float = LADDER_DEFAULTS["force_reference_gap_m"]
    km_saturation_per_A2: float = LADDER_DEFAULTS["km_saturation_per_A2"]
    inductance_gap_H: float = LADDER_DEFAULTS["inductance_gap_H"]
    inductance_gap_length_m: float = LADDER_DEFAULTS["inductance_gap_length_m"]
    eddy_time_constant_s: float = LADDER_DEFAULTS["eddy_time_constant_s"]
    coil_resistance_drift_ohm_per_s: float = LADDER_DEFAULTS["coil_resistance_drift_ohm_per_s"]

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            signed = f.name in _SIGNED
            if not (isinstance(value, (int, float)) and math.isfinite(value) and (signed or value > 0)):
                rule = "a finite number" if signed else "a finite number > 0"
                raise ValueError(f"PlantParams.{f.name} = {value!r}: must be {rule}")

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> PlantParams:
        """Read every constant from a compiled model, by name."""
        config = plugin_config(model)
        post_top_z = _geom_top_z(model, POST_GEOM)
        face_z = _geom_bottom_z(model, CORE_GEOM)
        radius = float(model.geom(BALL_GEOM).size[0])
        ctrlrange = model.actuator(COIL_ACTUATOR).ctrlrange
        return cls(
            mass_kg=float(model.body(BALL_BODY).mass[0]),
            radius_m=radius,
            gravity_m_s2=float(-model.opt.gravity[2]),
            travel_m=face_z - post_top_z - 2 * radius,
            voltage_limit_V=float(min(-ctrlrange[0], ctrlrange[1])),
            **{name: config[key] for name, key in PLUGIN_KEYS.items()},
        )

    @property
    def resistance_ohm(self) -> float:
        """R = R_c + R_s, the resistance the amplifier drives."""
        return self.coil_resistance_ohm + self.sense_resistance_ohm

    @property
    def coil_time_constant_s(self) -> float:
        """τ_c = L_c/(R_c + R_s) (37.5 ms)."""
        return self.inductance_H / self.resistance_ohm

    @property
    def on_post_gap_m(self) -> float:
        """T_b − ``POST_TOLERANCE_M``: a ball at this gap or beyond rests on the post [m]."""
        return self.travel_m - POST_TOLERANCE_M

    @property
    def ideal(self) -> bool:
        """No term of the ladder changes the force law: F = K_m·I²/(2·x_b²)."""
        return self.force_gap_offset_m == 0 and self.force_exponent == 2 and self.km_saturation_per_A2 == 0

    def force_N(self, current_A: float, gap_m: float) -> float:
        """F = K_m·I²/((1 + β·I²)·2·x_e²)·(x_r/x_e)^(n − 2), x_e = max(x_b + x_0, x_min) (the
        plugin's law, without the eddy lag) [N]."""
        x = max(gap_m + self.force_gap_offset_m, self.min_gap_m)
        return self.km * current_A**2 * self._gap_factor(x) / (1 + self.km_saturation_per_A2 * current_A**2)

    def _gap_factor(self, effective_gap_m: float) -> float:
        """h(x_e) = (x_r/x_e)^(n − 2)/(2·x_e²): F = K_m·I²·h/(1 + β·I²)."""
        x = effective_gap_m
        return (self.force_reference_gap_m / x) ** (self.force_exponent - 2) / (2 * x * x)

    @property
    def lift_off_current_A(self) -> float:
        """I_c0(T_b) = T_b·√(2·M_b·g/K_m): the least current that lifts the ball off the post (2.0 A)."""
        return self.equilibrium_current_A(self.travel_m)

    @property
    def can_lift_off(self) -> bool:
        """The amplifier's rail can drive the lift-off current: I_c0(T_b) ≤ V_max/(R_c + R_s)."""
        return self.lift_off_current_A <= self.voltage_limit_V / self.resistance_ohm

    def equilibrium_current_A(self, gap_m: float) -> float:
        """I_c0 = x_b0·√(2·M_b·g/K_m): the current that holds the ball at gap x_b0; with the
        ladder's force terms I_c0 = √(M·g/(K_m·h − M·g·β)) (module docstring; inf if K_m·h ≤ M·g·β:
        the saturated core cannot hold the ball there)."""
        if self.ideal:
            return gap_m * math.sqrt(2 * self.mass_kg * self.gravity_m_s2 / self.km)
        weight = self.mass_kg * self.gravity_m_s2
        x = max(gap_m + self.force_gap_offset_m, self.min_gap_m)
        denominator = self.km * self._gap_factor(x) - weight * self.km_saturation_per_A2
        return math.sqrt(weight / denominator) if denominator > 0 else math.inf

    def gain_at_m_per_A(self, gap_m: float) -> float:
        """K_b at x_b0, (∂F/∂I)/(∂F/∂x) = 2·x_e/(n·I_c0·(1 + β·I_c0²)): ``gain_m_per_A`` for the
        ideal law, the same at every gap."""
        if self.ideal:
            return self.gain_m_per_A
        current = self.equilibrium_current_A(gap_m)
        x = max(gap_m + self.force_gap_offset_m, self.min_gap_m)
        return 2 * x / (self.force_exponent * current * (1 + self.km_saturation_per_A2 * current**2))

    def inductance_at_H(self, gap_m: float) -> float:
        """L(x) = L_c + L_1/(1 + x/a), x = max(x_b, 0): the coil's inductance with the ball at ``gap_m``."""
        return self.inductance_H + self.inductance_gap_H / (1 + max(gap_m, 0.0) / self.inductance_gap_length_m)

    @property
    def gain_m_per_A(self) -> float:
        """K_b = x_b0/I_c0 = √(K_m/(2·M_b·g)), the same at every gap (0.0070 m/A)."""
        return math.sqrt(self.km / (2 * self.mass_kg * self.gravity_m_s2))

    def ball_pole_rad_s(self, gap_m: float) -> float:
        """ω_b = √(2g/x_b0) (57.18 rad/s at 6 mm): the open-loop poles are ±ω_b; with the
        ladder's force terms ω_b = √(n·g/x_e), x_e = x_b0 + x_0 (∂F/∂x = −n·F/x_e, F = M·g)."""
        if self.ideal:
            return math.sqrt(2 * self.gravity_m_s2 / gap_m)
        return math.sqrt(self.force_exponent * self.gravity_m_s2 / (gap_m + self.force_gap_offset_m))

    def time_constant_s(self, gap_m: float) -> float:
        """τ = 1/ω_b (0.0175 s at 6 mm, the paper's eq. 32)."""
        return 1 / self.ball_pole_rad_s(gap_m)


def plugin_config(model: mujoco.MjModel) -> dict[str, float]:
    """The electromagnet instance's <config>, as numbers, read from the compiled model."""
    instance = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_PLUGIN, PLUGIN_INSTANCE)
    if instance < 0:
        raise ValueError(f"the model has no plugin instance named {PLUGIN_INSTANCE!r}")
    start = model.plugin_attradr[instance]
    end = model.plugin_attradr[instance + 1] if instance + 1 < model.nplugin else model.npluginattr
    values = bytes(model.plugin_attr[start:end]).split(b"\0")
    # MuJoCo stores the values in the order the plugin registered its attributes; a ladder term
    # left out of the <config> (empty, or past the end) is at its default.
    defaults = {PLUGIN_KEYS[name]: value for name, value in LADDER_DEFAULTS.items()}
    out = dict(defaults)
    for key, value in zip(PLUGIN_KEYS.values(), values):
        if value:
            out[key] = float(value)
    return out


def _geom_top_z(model: mujoco.MjModel, name: str) -> float:
    geom = model.geom(name)
    return float(geom.pos[2] + geom.size[1])


def _geom_bottom_z(model: mujoco.MjModel, name: str) -> float:
    geom = model.geom(name)
    return float(geom.pos[2] - geom.size[1])
