"""The environment's settings, each checked once: an error names the field and what it allows.

``EnvOptions`` holds the task, the action, the episode, the sensor, the reward and the domain
randomisation; ``gymnasium.make("maglev/Levitation-v0", **fields)`` passes its fields.  Both it
and ``DomainRandomization`` are typed requests (``maglev.request``: frozen pydantic models, an
unknown field refused), each error a ``FieldError`` (a ``ValueError``) naming the field
(``randomization.mass_fraction=1.0: …``).  The plant's own numbers (the travel T_b, the physics
step) are read from the model, never copied.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Mapping
from typing import Annotated, Any, Literal, Self

from pydantic import Field, InstanceOf, field_validator, model_validator

from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A
from maglev.gym.observation import Observation
from maglev.gym.reward import REWARD_KINDS, Reward
from maglev.request import FieldError, Flag, Request, StrictNumber, WholeNumber, literal
from maglev.sim.fields import MAX_DELAY_MS, delay_samples, nominal_params, physics_step_s, whole_samples
from maglev.sim.status import DROP_MARGIN_M
from maglev.twin.model import OVERRIDABLE
from maglev.twin.plant import steps_per_period
from maglev.twin.quantities import fraction_field, select

#: the choices, as types (the fields' own: a type checker and the validation read them)
Task = Literal["setpoint", "servo"]
Action = Literal["current", "voltage"]
ActionUnits = Literal["normalized", "physical"]
InitialState = Literal["levitating", "post"]
#: The longest episode [s] (``sim.config.MAX_DURATION_S``'s hour).
MAX_EPISODE_S = 3600.0
#: Eq. (37)'s pattern stays within its centre ± 1.5 mm (|sin a + 0.5·sin b| ≤ 1.5).
SERVO_AMPLITUDE_MM = 1.5
#: The largest initial velocity a levitating start may be drawn with [mm/s].
MAX_INITIAL_VELOCITY_MM_S = 500.0

# The constants the per-episode randomisation draws are the quantity table's randomisable rows
# (``maglev.twin.quantities``); below is the spread of each that ``DomainRandomization.declared()``
# uses, the environment's own (narrower than the report's mismatch study, which uses the rows' spread).
#: name (as ``twin.load_model`` or ``twin.sensor.SensorParams`` names it) → (its
#: ``DomainRandomization`` field, the declared spread in that field's unit)
RANDOMISED_CONSTANTS = {
    "mass_kg": ("mass_fraction", 0.05),
    "km": ("km_fraction", 0.05),
    "coil_resistance_ohm": ("coil_resistance_fraction", 0.1),
    "inductance_H": ("inductance_fraction", 0.1),
    "sensitivity_m_per_V": ("sensor_gain_fraction", 0.02),
    "offset_m": ("sensor_offset_mm", 0.1),
}
#: the measurement chain's declared draws: σ's range [mm] and the largest added delay [ms]
DECLARED_NOISE_STD_MM = (0.0, 0.01)
DECLARED_ADDED_DELAY_MS = 2.0
#: the model's constants among them (drawn as fractions of the model's values, in this order)
PLANT_FRACTIONS = {q.name: fraction_field(q) for q in select(randomisable=True, in_model=True)}
#: the sensor's: its own gain K_s as a fraction, its offset x_o as ± mm
SENSOR_DRAWS = {name: field for name, (field, _) in RANDOMISED_CONSTANTS.items() if name not in OVERRIDABLE}


def highest_gap_mm() -> float:
    """T_b − 1 mm: the lowest a set-point or a levitating start may be (nearer the post, a
    ball resting on it is not lost, ``sim.status``) [mm]."""
    return (nominal_params().travel_m - DROP_MARGIN_M) * 1e3


#: a finite number (an int taken, true/false and text refused)
Number = StrictNumber
#: a fraction in [0, 1)
Fraction = Annotated[Number, Field(ge=0, lt=1)]
#: a delay [ms] in [0, MAX_DELAY_MS]
DelayMS = Annotated[Number, Field(ge=0, le=MAX_DELAY_MS)]


def _pair(field: str, value: Any) -> tuple[float, float]:
    """A (low, high) pair of finite numbers, or one number for both; a FieldError of ``field``."""
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = (value, value)
    try:
        low, high = value
    except (TypeError, ValueError):
        raise FieldError(field, "must be a number or a (low, high) pair", value) from None
    for end in (low, high):
        if isinstance(end, bool) or not isinstance(end, numbers.Real) or not math.isfinite(end):
            raise FieldError(field, "must be a number or a (low, high) pair of finite numbers", value)
    return float(low), float(high)


class DomainRandomization(Request):
    """Per-episode draws of the plant and its measurement chain, for sim-to-real work.

    Each plant constant is drawn uniformly within ± its fraction of the model's value and
    written into the model (``twin.load_model``), so the plant itself changes:

        M_b ~ U[(1 − f_M)·M_b0, (1 + f_M)·M_b0]     likewise K_m (f_K), R_c (f_R), L_c (f_L),
                                                    and the position sensor's own gain K_s (f_s)
        x_o ~ U[−o, o]                              the position sensor's offset, as gap [mm]
        σ   ~ U[σ_lo, σ_hi]                         the position sensor's noise [mm]
        n_a ~ U{0, 1, …, ⌊max_added_delay_ms/T⌋}    a transport delay added to the command [samples]

    All are off by default (fractions 0, ``noise_std_mm`` None: ``EnvOptions.noise_std_mm``);
    ``DomainRandomization.declared()`` (or ``randomization="declared"``) draws every one within
    the declared spreads (``RANDOMISED_CONSTANTS``).
    The current loop and every ``ControllerPolicy`` stay designed on the nominal model at the
    environment's fixed ``command_delay_ms``: a draw is a mismatch they do not know of.

    Attributes
    ----------
    mass_fraction, km_fraction, coil_resistance_fraction, inductance_fraction,
    sensor_gain_fraction : f_M, f_K, f_R, f_L, f_s, each in [0, 1).
    sensor_offset_mm : o [mm], in [0, 2].
    noise_std_mm : (σ_lo, σ_hi) [mm], 0 ≤ σ_lo ≤ σ_hi; None: no draw.
    max_added_delay_ms : the largest added delay [ms], ≥ 0.
    """

    mass_fraction: Fraction = 0.0
    km_fraction: Fraction = 0.0
    coil_resistance_fraction: Fraction = 0.0
    inductance_fraction: Fraction = 0.0
    sensor_gain_fraction: Fraction = 0.0
    sensor_offset_mm: Annotated[Number, Field(ge=0, le=2)] = 0.0
    noise_std_mm: tuple[float, float] | None = None
    max_added_delay_ms: DelayMS = 0.0

    @field_validator("noise_std_mm", mode="before")
    @classmethod
    def _noise(cls, value: Any) -> Any:
        if value is None:
            return None
        low, high = _pair("noise_std_mm", value)
        if not 0 <= low <= high:
            raise FieldError("noise_std_mm", "must be (low, high) with 0 ≤ low ≤ high [mm]", value)
        return low, high

    @classmethod
    def declared(cls) -> DomainRandomization:
        """Every draw within its declared spread (``RANDOMISED_CONSTANTS``, ``DECLARED_…``)."""
        return cls(
            **dict(RANDOMISED_CONSTANTS.values()),
            noise_std_mm=DECLARED_NOISE_STD_MM,
            max_added_delay_ms=DECLARED_ADDED_DELAY_MS,
        )

    @property
    def varies_plant(self) -> bool:
        """A draw changes the model (so each episode compiles its own)."""
        return any(getattr(self, name) > 0 for name in PLANT_FRACTIONS.values())


class EnvOptions(Request):
    """Everything an episode of the Levitation environment depends on (SI units unless named).

    Attributes
    ----------
    task : ``setpoint``: hold a constant set-point; ``servo``: track eq. (37)'s multi-sine,
        centred at the set-point (the ``servo`` scenario's reference).
    action : ``current``: the coil-current command [A] in [0, 3], through the PI current loop;
        ``voltage``: the amplifier's voltage [V] in [−24, 24], the current loop off.
    action_units : ``normalized``: the action a ∈ [−1, 1] is the command u = c + h·a (c, h the
        centre and half-width of the range above: 0–3 A is 1.5 + 1.5·a); ``physical``: u itself
        (today's); beyond the range, the current loop or the amplifier clips it.
    observation : what the policy observes (``maglev.gym.observation``): an ``Observation``, a
        table of its fields, or ``history`` (default), ``legacy`` (today's), ``privileged``.
    rate_hz : the control rate: 1000 Hz, or 1000/n (500 Hz: Quanser's 2 ms).
    episode_s : the episode's length [s]; it is truncated after round(episode_s·rate_hz) steps.
    initial : ``levitating``: at rest in equilibrium at x_0 = r_0 + U[−δ, δ]; ``post``: resting
        on the post, the reference slewing up from it (``slew_mm_s``).
    setpoint_mm : the set-point (or the pattern's centre) is drawn uniformly from this
        (low, high) range [mm] each episode; a number fixes it.
    initial_offset_mm : δ, the largest distance of a levitating start from the set-point [mm].
    initial_velocity_mm_s : v, a levitating start moves at U[−v, v] [mm/s] (0: at rest).
    slew_mm_s : the reference's slew limit from the post [mm/s] (Quanser's 5 mm/s).
    command_delay_ms : a transport delay on the action, whole samples [ms], known to the
        controllers ``ControllerPolicy`` designs.
    noise_std_mm : σ of the position sensor's noise, as gap [mm].
    ideal_sensor : read the true gap and current (no noise, no ADC), for verification.
    reward : the reward (``maglev.gym.reward``): a ``Reward``, a table of its fields, or
        ``shaped`` (default) or ``legacy`` (today's: ``Reward.legacy()``).
    randomization : the per-episode draws (``DomainRandomization``), a table of its fields, or
        ``declared`` (every draw within its declared spread).
    plant : the terms of the plant's ladder the episodes' plant has, as run settings
        (``{"force_gap_offset_mm": 0.3}``, ``docs/plant.md``; ``maglev config --schema`` lists
        them); the randomisation draws about that plant.  The current loop and every
        ``ControllerPolicy`` stay designed on the ideal nominal model: a term is a mismatch
        they do not know of, as on a rig.  (``ideal_sensor`` reads the true gap: the sensor's
        quadratic term too is then not applied.)
    render_width_px, render_height_px : the ``rgb_array`` frame's size.
    """

    task: Task = "setpoint"
    action: Action = "current"
    action_units: ActionUnits = "normalized"
    observation: InstanceOf[Observation] = Field(default_factory=Observation)
    rate_hz: Annotated[Number, Field(gt=0)] = 1000.0
    episode_s: Annotated[Number, Field(gt=0, le=MAX_EPISODE_S)] = 2.0
    initial: InitialState = "levitating"
    setpoint_mm: tuple[float, float] = (7.0, 11.0)
    initial_offset_mm: Annotated[Number, Field(ge=0)] = 0.5
    initial_velocity_mm_s: Annotated[Number, Field(ge=0, le=MAX_INITIAL_VELOCITY_MM_S)] = 0.0
    slew_mm_s: Annotated[Number, Field(gt=0)] = 5.0
    command_delay_ms: DelayMS = 0.0
    noise_std_mm: Annotated[Number, Field(ge=0)] = 0.005
    ideal_sensor: Flag = False
    reward: InstanceOf[Reward] = Field(default_factory=Reward)
    randomization: InstanceOf[DomainRandomization] = Field(default_factory=DomainRandomization)
    plant: dict[str, float] = Field(default_factory=dict)
    render_width_px: Annotated[WholeNumber, Field(ge=16, le=4096)] = 640
    render_height_px: Annotated[WholeNumber, Field(ge=16, le=4096)] = 480

    def __hash__(self) -> int:  # ``plant`` is a table: the other fields hash the options
        return hash(tuple(v for k, v in self.__dict__.items() if k in type(self).model_fields and k != "plant"))

    @field_validator("observation", mode="before")
    @classmethod
    def _observation(cls, value: Any) -> Observation:
        if isinstance(value, Mapping):
            return _nested("observation", value, Observation)
        return Observation.parse(value)

    @field_validator("rate_hz")
    @classmethod
    def _rate(cls, rate: float) -> float:
        step = physics_step_s()
        try:
            steps_per_period(1.0 / rate, step)
        except ValueError:
            raise FieldError(
                "rate_hz", f"must be {1 / step:g}/n Hz for a whole n (the physics step is {step * 1e3:g} ms)", rate
            ) from None
        return rate

    @field_validator("setpoint_mm", mode="before")
    @classmethod
    def _setpoint(cls, value: Any) -> tuple[float, float]:
        return _pair("setpoint_mm", value)

    @field_validator("reward", mode="before")
    @classmethod
    def _reward(cls, value: Any) -> Reward:
        if isinstance(value, str) and value in REWARD_KINDS:
            return Reward.legacy() if value == "legacy" else Reward()
        return _nested("reward", value, Reward)

    @field_validator("randomization", mode="before")
    @classmethod
    def _randomization(cls, value: Any) -> DomainRandomization:
        if isinstance(value, str) and value == "declared":
            return DomainRandomization.declared()
        if isinstance(value, str):
            raise FieldError(
                "randomization", "must be a DomainRandomization, a table of its fields, or 'declared'", value
            )
        return _nested("randomization", value, DomainRandomization)

    @field_validator("plant", mode="before")
    @classmethod
    def _plant(cls, value: Any) -> dict[str, float]:
        return _ladder_terms(value)

    @model_validator(mode="after")
    def _together(self) -> Self:
        """The checks that read several fields: the episode's length in steps, the set-points'
        reach, the delay in whole samples, the observation's delay slots."""
        rate = self.rate_hz
        if round(self.episode_s * rate) < 1:
            raise FieldError("episode_s", f"must be at least one control period ({1e3 / rate:g} ms)", self.episode_s)
        top_mm = highest_gap_mm()
        low, high = self.setpoint_mm
        # how far the reference (servo) or the start (levitating) may stray from a set-point
        reach, what = 0.0, "set-points"
        if self.initial == "levitating" and self.initial_offset_mm > reach:
            reach, what = self.initial_offset_mm, "set-points ± {initial_offset_mm}"
        if self.task == "servo" and reach < SERVO_AMPLITUDE_MM:
            reach, what = SERVO_AMPLITUDE_MM, f"eq. (37)'s centre ± {SERVO_AMPLITUDE_MM:g} mm"
        if not (low - reach > 0 and low <= high and high + reach <= top_mm):
            within = f"the {what} within (0, {top_mm:g}] mm (up to 1 mm below the post)"
            if low == high:  # one set-point (a number, or reset(options=…)'s): named as given
                raise FieldError("setpoint_mm", f"must put {within}", low)
            raise FieldError("setpoint_mm", f"must be (low, high) with low ≤ high and {within}", self.setpoint_mm)
        if not whole_samples(self.command_delay_ms * 1e-3, 1.0 / rate):
            raise FieldError(
                "command_delay_ms", f"must be a whole number of {1e3 / rate:g} ms samples", self.command_delay_ms
            )
        observation = self.observation
        tau_ms = self.max_delay_samples * self.dt * 1e3
        if observation.delay_slots and observation.max_delay_ms is None:  # τ_max settled: 4 ms or the longest delay
            settled = {**observation.model_dump(), "max_delay_ms": max(observation.delay_ms, round(tau_ms, 9))}
            object.__setattr__(self, "observation", _nested("observation", settled, Observation))  # checked
        elif observation.delay_slots and tau_ms > observation.delay_ms + 1e-9:
            raise FieldError(
                "observation.max_delay_ms",
                f"the command delay here reaches {tau_ms:g} ms ({{command_delay_ms}} plus "
                f"randomization.max_added_delay_ms): give {tau_ms:g} ms or more",
                observation.delay_ms,
            )
        return self

    # ---- derived ---------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """The control period T = 1/rate [s]."""
        return 1.0 / self.rate_hz

    @functools.cached_property  # read twice a step: computed once (the options are frozen)
    def episode_steps(self) -> int:
        """N, the steps after which an episode is truncated."""
        return round(self.episode_s * self.rate_hz)

    @property
    def command_delay_samples(self) -> int:
        return delay_samples(self.command_delay_ms * 1e-3, self.dt)

    @property
    def max_added_delay_samples(self) -> int:
        """⌊max_added_delay_ms/T⌋, the largest delay the randomisation adds [samples]."""
        return delay_samples(self.randomization.max_added_delay_ms * 1e-3, self.dt)

    @property
    def action_limits(self) -> tuple[float, float]:
        """The action's range: [0, 3] A, or [−V_max, V_max] V (the amplifier's rail, from the model)."""
        if self.action == "current":
            return CURRENT_COMMAND_LIMITS_A
        rail = nominal_params().voltage_limit_V
        return -rail, rail

    @property
    def max_delay_samples(self) -> int:
        """n_max: the fixed delay plus the largest added one [samples]."""
        return self.command_delay_samples + self.max_added_delay_samples

    @property
    def model_terms(self) -> dict[str, float]:
        """``plant``'s terms of the model (the electromagnet plugin's), as ``twin.load_model`` takes them."""
        from maglev.sim.config import RunConfig

        return RunConfig().with_overrides(self.plant).plant_overrides()

    @property
    def drifts(self) -> bool:
        """``plant`` has a coil-resistance drift: R_c + Ṙ_c·t reads the model's clock, which
        each episode restarts (a batch's members share one clock: ``LevitationVectorEnv``)."""
        return bool(self.plant.get("coil_resistance_drift_ohm_per_s", 0.0))

    @property
    def sensor_terms(self) -> dict[str, Any]:
        """``plant``'s terms of the position sensor, as ``twin.sensor.SensorParams`` takes them (SI)."""
        return {q.key: self.plant[q.name] * q.si_per_unit for q in LADDER if not q.in_model and q.name in self.plant}

    @property
    def action_scale(self) -> float:
        """u_max of the reward's effort term: 3 A, or the rail [V]."""
        return max(abs(limit) for limit in self.action_limits)


#: the plant's ladder (``twin.quantities``): the terms ``EnvOptions.plant`` may set
LADDER = select(ladder=True)


def _ladder_terms(plant: Any) -> dict[str, float]:
    """``plant`` checked: a table of the ladder's terms, each value as a run checks it."""
    from maglev.sim.config import RunConfig

    names = [q.name for q in LADDER]
    if not isinstance(plant, Mapping):
        raise FieldError("plant", f"must be a table of the plant's ladder terms ({', '.join(names)})", plant)
    unknown = sorted(set(plant) - set(names))
    if unknown:
        raise FieldError("plant", f"not a term of the plant's ladder; allowed: {', '.join(names)}", key=unknown[0])
    terms = {}
    for name, value in plant.items():  # each term as a run checks it (no rule spans two terms)
        try:
            terms[name] = float(RunConfig().with_overrides({name: value}).get(name))
        except ValueError as error:  # the run settings' own words, its entry named: plant['force_exponent']=5.0
            detail = str(error).removeprefix(f"{name} = {value!r}: ")
            raise FieldError("plant", literal(detail), value, key=name) from None
    return terms


def _nested(name: str, value: Any, kind: type[Request]) -> Any:
    """A nested settings object (a typed request), or a table of its fields, its errors named as
    fields of ``name`` (``reward.error_scale_mm=0.0``)."""
    if isinstance(value, kind):
        return value
    if not isinstance(value, Mapping):
        raise FieldError(name, f"must be a {kind.__name__} or a table of its fields", value)
    if not all(isinstance(key, str) for key in value):
        raise FieldError(name, f"must be a table of a {kind.__name__}'s fields, by name", value)
    try:
        return kind(**value)
    except FieldError as error:
        raise FieldError(f"{name}.{error.field}", error.detail, error.value, error.key) from None
