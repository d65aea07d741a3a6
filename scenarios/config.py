"""One run's settings, as validated data.  Scenarios are defaults for these fields.

Every field has its unit in its name.  ``RunConfig.with_overrides`` takes ``--set
key=value`` text or typed values, and rejects unknown keys and bad values with a message
naming the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, fields

from controllers.base import DESIGN_GAP_M
from controllers.eimc import PAPER_K2_THETA_S, PAPER_THETA_S
from scenarios.build import CONTROLLERS, ControllerSettings
from twin.model import load_model

REFERENCES = ("servo", "setpoint")
DROPOUTS = ("none", "stuck", "zero")
INITIAL_STATES = ("post", "levitating")
DISTURBANCES = ("none", "output", "force", "input")
#: a run longer than this needs ``force=True`` (a typo guard: 1 h simulated takes ~1 min)
MAX_DURATION_S = 3600.0

#: RunConfig fields that are plant constants (``twin.load_model`` keywords)
PLANT_FIELDS = ("mass_kg", "km", "coil_resistance_ohm", "inductance_H")

#: optional fields whose values must be negative (K_c has the sign of K)
NEGATIVE_FIELDS = ("k2_kc_A_per_m",)

#: the names ``maglev run`` options use, for the fields they set
ALIASES = {
    "lambda": "lambda_s",
    "duration": "duration_s",
    "rate": "rate_hz",
    "delay": "delay_ms",
}


@dataclass(frozen=True)
class RunConfig:
    """Everything one simulated run depends on.

    Attributes
    ----------
    controller : "eimc", "piv" or "imc".
    lambda_s : the IMC filter's λ (EIMC, IMC).
    theta_ms : the model delay θ (EIMC, IMC; eq. 32: 1 ms).
    k2_theta_ms : the θ at which K2's rule is evaluated (EIMC; eq. 35: 10 ms).
    design_gap_mm : the gap every design linearises at (eq. 32: 6 mm).
    rate_hz : the control rate; 1/(n·h) for the model's physics step h (1 ms: 1000/n Hz).
    duration_s : simulated time.
    seed : the sensor-noise seed.
    ideal_sensor : no noise, no quantisation.
    noise_std_mm : σ of the position sensor's noise, as gap.
    delay_ms : an added transport delay on the current command (whole samples).
    update_model_delay : the EIMC/IMC model delay becomes θ + delay_ms.
    reference : "servo" (eq. 37) or "setpoint" (constant ``setpoint_mm``).
    setpoint_mm : the set-point, and the centre of the servo pattern (Table 1's 9 mm).
    slew_mm_s : the reference's slew limit (5 mm/s).
    initial : "post" (resting on the post) or "levitating" (in equilibrium at the first reference).
    disturbance : "none", "output" (added to the measured gap), "force" (on the ball, downward)
        or "input" (a current added at the plant input, eq. 10's d).
    disturbance_output_mm, disturbance_force_N, disturbance_input_A : its size, by kind.
    disturbance_start_s, disturbance_end_s : when it acts.
    mass_kg, km, coil_resistance_ohm, inductance_H : the true plant's constants, written into
        the model (None: as in models/maglev.xml).  The controllers are always designed on the
        nominal model, so a change here is a model mismatch, as on a real rig.
    k2_kc_A_per_m, k2_tau_s : K2 given directly (K_c < 0, τ_c > 0) instead of eqs. (24)–(25);
        None: the rule.
    fault_start_s, fault_end_s : the window every fault below acts in.
    fault_dropout : "none", "stuck" (the sensor holds its last reading) or "zero" (it reads 0 V,
        the post).
    fault_spike_mm, fault_spike_rate_hz : sensor spikes of ± this size at this mean rate.
    fault_voltage_limit_V : the amplifier's limit, lowered (None: no fault).
    fault_resistance_drift_ohm_per_s : the coil's resistance rises at this rate (heating),
        and stays at its last value after the window.
    fault_mass_kg : the ball's mass from fault_start_s on (None: no fault).
    fault_lost_sample_prob : each control sample in the window is lost with this probability
        (the DAQ holds its last output; 1 loses them all).
    force : allow a run longer than ``MAX_DURATION_S``.
    """

    controller: str = "eimc"
    lambda_s: float = 0.2
    theta_ms: float = PAPER_THETA_S * 1e3
    k2_theta_ms: float = PAPER_K2_THETA_S * 1e3
    design_gap_mm: float = DESIGN_GAP_M * 1e3
    rate_hz: float = 1000.0
    duration_s: float = 60.0
    seed: int = 0
    ideal_sensor: bool = False
    noise_std_mm: float = 0.005
    delay_ms: float = 0.0
    update_model_delay: bool = True
    reference: str = "servo"
    setpoint_mm: float = 9.0
    slew_mm_s: float = 5.0
    initial: str = "post"
    disturbance: str = "none"
    disturbance_output_mm: float = 0.2
    disturbance_force_N: float = 0.1
    disturbance_input_A: float = 0.1
    disturbance_start_s: float = 20.0
    disturbance_end_s: float = 22.0
    mass_kg: float | None = None
    km: float | None = None
    coil_resistance_ohm: float | None = None
    inductance_H: float | None = None
    k2_kc_A_per_m: float | None = None
    k2_tau_s: float | None = None
    fault_start_s: float = 10.0
    fault_end_s: float = 10.1
    fault_dropout: str = "none"
    fault_spike_mm: float = 0.0
    fault_spike_rate_hz: float = 2.0
    fault_voltage_limit_V: float | None = None
    fault_resistance_drift_ohm_per_s: float = 0.0
    fault_mass_kg: float | None = None
    fault_lost_sample_prob: float = 0.0
    force: bool = False

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "float | None":
                sign = -1 if f.name in NEGATIVE_FIELDS else 1
                if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                          or not math.isfinite(value) or sign * value <= 0):
                    _fail(f.name, value, f"a number {'< 0' if sign < 0 else '> 0'}, or none (the default)")
            elif f.type in ("float", float):
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                    _fail(f.name, value, "a finite number")
            elif f.type in ("int", int) and (isinstance(value, bool) or not isinstance(value, int)):
                _fail(f.name, value, "a whole number")
            elif f.type in ("bool", bool) and not isinstance(value, bool):
                _fail(f.name, value, "true or false")
        _choice("controller", self.controller, tuple(CONTROLLERS))
        _choice("reference", self.reference, REFERENCES)
        _choice("initial", self.initial, INITIAL_STATES)
        _choice("disturbance", self.disturbance, DISTURBANCES)
        _choice("fault_dropout", self.fault_dropout, DROPOUTS)
        for name in ("lambda_s", "rate_hz", "slew_mm_s", "k2_theta_ms"):
            if not getattr(self, name) > 0:
                _fail(name, getattr(self, name), "> 0")
        for name in ("theta_ms", "delay_ms", "noise_std_mm", "disturbance_start_s", "disturbance_end_s",
                     "fault_start_s", "fault_end_s", "fault_spike_mm", "fault_spike_rate_hz",
                     "fault_resistance_drift_ohm_per_s"):
            if not getattr(self, name) >= 0:
                _fail(name, getattr(self, name), "≥ 0")
        for name in ("setpoint_mm", "design_gap_mm"):
            if not (0 < getattr(self, name) <= 14):
                _fail(name, getattr(self, name), "in (0, 14] mm, the ball's travel")
        if not self.duration_s > 0:
            _fail("duration_s", self.duration_s, "> 0 s")
        if self.duration_s > MAX_DURATION_S and not self.force:
            _fail("duration_s", self.duration_s, f"≤ {MAX_DURATION_S:g} s (or pass --force for a longer run)")
        period = 1 / self.rate_hz
        step = physics_step_s()
        steps = round(period / step)
        if steps < 1 or abs(steps * step - period) > 1e-9 * period:
            _fail("rate_hz", self.rate_hz, f"{1 / step:g}/n Hz for a whole n (the physics step is {step * 1e3:g} ms)")
        samples = self.delay_ms * 1e-3 * self.rate_hz
        if abs(samples - round(samples)) > 1e-9:
            _fail("delay_ms", self.delay_ms, f"a whole number of {period * 1e3:g} ms samples at {self.rate_hz:g} Hz")
        if self.disturbance_end_s < self.disturbance_start_s:
            _fail("disturbance_end_s", self.disturbance_end_s, f"≥ disturbance_start_s = {self.disturbance_start_s}")
        if self.fault_end_s < self.fault_start_s:
            _fail("fault_end_s", self.fault_end_s, f"≥ fault_start_s = {self.fault_start_s}")
        if not (0 <= self.fault_lost_sample_prob <= 1):
            _fail("fault_lost_sample_prob", self.fault_lost_sample_prob, "a probability in [0, 1]")
        self.controller_settings()  # the design's own checks (θ/τ₁ of eq. 24 is checked at build)

    # ---- derived ---------------------------------------------------------------------------
    @property
    def delay_samples(self) -> int:
        return round(self.delay_ms * 1e-3 * self.rate_hz)

    @property
    def samples(self) -> int:
        return max(1, round(self.duration_s * self.rate_hz))

    def plant_overrides(self) -> dict[str, float]:
        """The constants to write into the model (``twin.load_model``'s keywords)."""
        return {name: getattr(self, name) for name in PLANT_FIELDS if getattr(self, name) is not None}

    def controller_settings(self) -> ControllerSettings:
        theta_ms = self.theta_ms + (self.delay_ms if self.update_model_delay else 0.0)
        return ControllerSettings(kind=self.controller, rate_hz=self.rate_hz, lambda_s=self.lambda_s,
                                  theta_s=theta_ms * 1e-3, k2_theta_s=self.k2_theta_ms * 1e-3,
                                  design_gap_m=self.design_gap_mm * 1e-3, k2_gain=self.k2_kc_A_per_m,
                                  k2_tau_s=self.k2_tau_s)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    # ---- overrides -------------------------------------------------------------------------
    def with_overrides(self, overrides: dict) -> RunConfig:
        """A copy with ``overrides`` applied: keys are field names (or ``ALIASES``); values
        are typed, or text as ``--set key=value`` gives them."""
        by_name = {f.name: f for f in fields(self)}
        changes = {}
        for key, value in overrides.items():
            name = ALIASES.get(key, key)
            if name not in by_name:
                allowed = ", ".join(sorted(set(by_name) | set(ALIASES)))
                raise ValueError(f"unknown setting {key!r}; allowed: {allowed}")
            changes[name] = parse_value(name, by_name[name].type, value) if isinstance(value, str) else value
        return dataclasses.replace(self, **changes)


@functools.lru_cache(maxsize=1)
def physics_step_s() -> float:
    """The timestep of models/maglev.xml (read from the model: its one source)."""
    return float(load_model().opt.timestep)


def parse_value(name: str, kind, text: str):
    """Text to the field's type, or a ValueError naming the field."""
    text = text.strip()
    if kind == "float | None":
        return None if text.lower() in ("none", "") else parse_value(name, float, text)
    kind = {"float": float, "int": int, "bool": bool, "str": str}.get(kind, kind)
    if kind is bool:
        lowered = text.lower()
        if lowered in ("1", "true", "yes", "on"):
            return True
        if lowered in ("0", "false", "no", "off"):
            return False
        _fail(name, text, "true or false")
    if kind is int:
        try:
            return int(text)
        except ValueError:
            _fail(name, text, "a whole number")
    if kind is float:
        try:
            value = float(text)
        except ValueError:
            _fail(name, text, "a number")
        if not math.isfinite(value):
            _fail(name, text, "a finite number")
        return value
    return text


def _choice(name: str, value, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        _fail(name, value, "one of " + ", ".join(allowed))


def _fail(name: str, value, allowed: str):
    raise ValueError(f"{name} = {value!r}: must be {allowed}")
