"""One run's settings, declared once: each field's type, unit, range and choices.

``RunConfig`` is a frozen pydantic model.  Its fields carry their unit in their name and
their meaning in their description (``maglev config --schema`` prints the JSON Schema an
editor can check a settings file against).  The controller's own parameters live in
``controller_params`` and are checked by the controller's own schema (``controller.KEY``
on the command line, a ``[controller]`` table in a settings file).

Every user-facing way in goes through :meth:`RunConfig.with_overrides`: typed values (from
Python, TOML or JSON) are checked strictly; text (``--set key=value``) is parsed by the
field's declared type first.  Any problem is a :class:`sim.errors.ConfigError` naming the
field, the value and what is allowed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal, NoReturn

from pydantic import BaseModel, Field, ValidationError, ValidationInfo, create_model, field_validator, model_validator

from maglev.controllers.base import SETPOINT_MM
from maglev.controllers.watchdog import DEFAULT_LIMIT_S
from maglev.sim import registry
from maglev.sim.errors import ConfigError
from maglev.sim.fields import (
    SETTINGS_CONFIG,
    DelayMS,
    GapMM,
    NonNegative,
    Positive,
    config_error,
    delay_samples,
    parse_text,
    physics_step_s,
    travel_mm,
    whole_samples,
)
from maglev.twin.quantities import RANGE_FACTOR, Quantity, quantity, select
from maglev.twin.sensor import SensorParams

#: a run longer than this needs ``force=True`` (a typo guard: 1 h simulated takes ~40 s)
MAX_DURATION_S = 3600.0
#: the slowest control rate [Hz]: one period of at most 1 s, already ~57 times the ball's unstable
#: time constant (17.5 ms at 9 mm); a slower one is no control loop, and its period alone would
#: take the physics ~1000 steps a second of it
MIN_RATE_HZ = 1.0

#: RunConfig fields that are quantities of the plant or its sensor (``twin.quantities``' run settings)
QUANTITY_FIELDS = tuple(q.name for q in select(run_setting=True))
#: those that are plant constants (``twin.load_model`` keywords; None: the model's value)
PLANT_FIELDS = tuple(q.name for q in select(run_setting=True, in_model=True))
#: the ladder's terms off (twin.quantities): not written into the model at these values
_OFF = {q.name: q.nominal for q in select(run_setting=True, ladder=True)}
#: a true plant constant may differ from the model's by at most this factor
PLANT_RANGE = RANGE_FACTOR

#: the names ``maglev run`` options use, for the settings they set
ALIASES = {
    "lambda": "controller.lambda_s",
    "duration": "duration_s",
    "rate": "rate_hz",
    "delay": "delay_ms",
}

CONTROLLER_PREFIX = "controller."

_SENSOR = SensorParams()  # the sensor's nominal settings: their one source

PositiveOrNone = Positive | None


class _Settings(BaseModel):
    """The run's settings up to the plant's quantities (``RunConfig`` adds those, then the faults)."""

    model_config = SETTINGS_CONFIG

    controller: str = Field(
        "eimc", description="the position controller: a registered name (maglev list) or module:attr"
    )
    controller_params: dict[str, Any] = Field(
        default_factory=dict,
        validate_default=True,
        description="the controller's own parameters, checked by its schema",
    )
    rate_hz: Positive = Field(1000.0, description="control rate [Hz]: 1/(n·h) for the model's physics step h")
    duration_s: Positive = Field(60.0, description="simulated time [s]")
    seed: int = Field(0, ge=0, description="seed of the sensor noise (and of the random faults)")
    ideal_sensor: bool = Field(False, description="no noise, no quantisation")
    noise_std_mm: NonNegative = Field(
        _SENSOR.noise_std_m * 1e3, description="σ of the position sensor's noise, as gap [mm]"
    )
    delay_ms: DelayMS = Field(0.0, description="an added transport delay on the current command [ms], whole samples")
    reference: Literal["servo", "setpoint", "square"] = Field(
        "servo",
        description="servo: the eq. (37) multi-sine; setpoint: constant setpoint_mm; square: a square "
        "wave about setpoint_mm",
    )
    setpoint_mm: GapMM = Field(
        SETPOINT_MM, description="the set-point, and the centre of the servo pattern [mm] (Table 1's 9 mm)"
    )
    slew_mm_s: Positive = Field(5.0, description="the reference's slew limit [mm/s] (Quanser's 5 mm/s)")
    slew_limit: bool = Field(True, description="the reference moves no faster than slew_mm_s (false: raw steps)")
    square_amplitude_mm: Positive = Field(
        1.0, description="the square wave's amplitude [mm]: it steps between setpoint_mm ± this"
    )
    square_period_s: Positive = Field(
        4.0, description="the square wave's period [s]; it starts at setpoint_mm + amplitude (the ball lower)"
    )
    initial: Literal["post", "levitating"] = Field(
        "post", description="post: resting on the post; levitating: in equilibrium at the first reference"
    )
    disturbance: Literal["none", "output", "force", "input"] = Field(
        "none",
        description="output: added to the measured gap; force: on the ball, downward; input: a current "
        "added at the plant input (eq. 10's d)",
    )
    disturbance_output_mm: float = Field(0.2, description="the output disturbance [mm]")
    disturbance_force_N: float = Field(0.1, description="the force disturbance [N], downward")
    disturbance_input_A: float = Field(0.1, description="the input disturbance [A]")
    disturbance_start_s: NonNegative = Field(20.0, description="when the disturbance starts [s]")
    disturbance_end_s: NonNegative = Field(22.0, description="when it ends [s]")


def _quantity_field(q: Quantity) -> tuple[Any, Any]:
    """A run setting for a row of ``twin.quantities``: a plant constant is None (the model's
    value) unless set; a sensor constant defaults to the sensor's nominal value."""
    what = f"the true {q.description} [{q.unit}]"
    if q.ladder:  # a term beyond the ideal plant (twin.quantities), off at its nominal value
        return float, Field(
            q.nominal, ge=q.low, le=q.high, description=f"{what} (default {q.nominal:g}: off; docs/plant.md)"
        )
    if q.in_model:
        return PositiveOrNone, Field(
            None, description=f"{what} (none: the model's); the controllers stay designed on the nominal model"
        )
    if q.bounds is not None:
        return float, Field(q.nominal, ge=q.low, le=q.high, description=f"{what} (default: the sensor's nominal)")
    return Positive, Field(q.nominal, description=f"{what} (default: the sensor's nominal)")


# The run settings of twin.quantities, one per row (typed Any: its fields are made from the table)
_QUANTITY_FIELDS: dict[str, Any] = {q.name: _quantity_field(q) for q in select(run_setting=True)}
_WithQuantities: Any = create_model("_WithQuantities", __base__=_Settings, **_QUANTITY_FIELDS)


class RunConfig(_WithQuantities):
    """Everything one simulated run depends on (see each field's description)."""

    fault_start_s: NonNegative = Field(10.0, description="the window every fault acts in starts [s]")
    fault_end_s: NonNegative = Field(10.1, description="and ends [s]")
    fault_dropout: Literal["none", "stuck", "zero"] = Field(
        "none", description="stuck: the sensor holds its last reading; zero: it reads 0 V (the post)"
    )
    fault_spike_mm: NonNegative = Field(0.0, description="sensor spikes of ± this size [mm]")
    fault_spike_rate_hz: NonNegative = Field(2.0, description="their mean rate [Hz]")
    fault_voltage_limit_V: PositiveOrNone = Field(None, description="the amplifier's limit, lowered [V]")
    fault_resistance_drift_ohm_per_s: NonNegative = Field(
        0.0, description="the coil's resistance rises at this rate [Ω/s] (heating), held after the window"
    )
    fault_mass_kg: PositiveOrNone = Field(None, description="the ball's mass from fault_start_s on [kg]")
    fault_lost_sample_prob: float = Field(
        0.0, ge=0, le=1, description="each control sample in the window is lost with this probability (the DAQ holds)"
    )
    controller_time_limit_s: Positive = Field(
        DEFAULT_LIMIT_S,
        description="one controller step longer than this [s] ends the run with status controller_error",
    )
    contact_gating: bool = Field(
        True,
        description="skip MuJoCo's collision detection in each control period in "
        "which no contact is possible (the trajectory is bit-identical; "
        "off only to check that)",
    )
    design_on: Literal["nominal", "plant"] = Field(
        "nominal",
        description="nominal: the controllers are designed on models/maglev.xml as it stands (other "
        "plant constants are a mismatch); plant: on this run's plant constants (a "
        "controller re-designed for a calibrated rig)",
    )
    force: bool = Field(False, description=f"allow a run longer than {MAX_DURATION_S:g} s")

    # ---- checks that need the model or more than one field ---------------------------------
    @field_validator(*(q.name for q in select(run_setting=True, bounds=None)), "fault_mass_kg")
    @classmethod
    def _quantity_in_range(cls, value: float | None, info: ValidationInfo) -> float | None:
        assert info.field_name is not None  # pydantic names the field a field validator checks
        q = quantity("mass_kg" if info.field_name == "fault_mass_kg" else info.field_name)
        if value is not None and not q.allows(value):
            where = "model's" if q.in_model else "sensor's"
            raise ValueError(
                f"must be within a factor {RANGE_FACTOR:g} of the {where} {q.nominal:g} {q.unit} "
                f"([{q.low:g}, {q.high:g}] {q.unit})"
            )
        return value

    @field_validator("noise_std_mm", "fault_spike_mm")
    @classmethod
    def _within_the_sensors_reach(cls, value: float) -> float:
        if value > travel_mm():  # the sensor reads the travel only: a wider noise overflows its ADC
            raise ValueError(f"must be ≤ {travel_mm():g} mm, the ball's whole travel (what the sensor can read)")
        return value

    @field_validator("controller")
    @classmethod
    def _known_controller(cls, ref: str) -> str:
        registry.resolve(ref)
        return ref

    @field_validator("controller_params")
    @classmethod
    def _controller_params(cls, values: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        if "controller" not in info.data:  # the controller itself was refused
            return values
        return registry.resolve(info.data["controller"]).validate_params(values).model_dump()

    @model_validator(mode="after")
    def _consistent(self) -> RunConfig:
        if self.duration_s > MAX_DURATION_S and not self.force:
            _fail("duration_s", self.duration_s, f"≤ {MAX_DURATION_S:g} s (or pass --force for a longer run)")
        step = physics_step_s()
        if self.rate_hz < MIN_RATE_HZ:
            _fail("rate_hz", self.rate_hz, f"≥ {MIN_RATE_HZ:g} Hz, {1 / step:g}/n Hz for a whole n")
        steps = round(1 / (self.rate_hz * step))
        if steps < 1 or abs(steps * step * self.rate_hz - 1) > 1e-9:
            _fail("rate_hz", self.rate_hz, f"{1 / step:g}/n Hz for a whole n (the physics step is {step * 1e3:g} ms)")
        if not whole_samples(self.delay_ms * 1e-3, self.dt):
            _fail(
                "delay_ms", self.delay_ms, f"a whole number of {1e3 / self.rate_hz:g} ms samples at {self.rate_hz:g} Hz"
            )
        if self.disturbance_end_s < self.disturbance_start_s:
            _fail("disturbance_end_s", self.disturbance_end_s, f"≥ disturbance_start_s = {self.disturbance_start_s}")
        if self.reference == "square":
            low, high = self.setpoint_mm - self.square_amplitude_mm, self.setpoint_mm + self.square_amplitude_mm
            if not (low > 0 and high <= travel_mm()):
                _fail(
                    "square_amplitude_mm",
                    self.square_amplitude_mm,
                    f"such that setpoint_mm ± it stays in (0, {travel_mm():g}] mm (it spans {low:g}–{high:g} mm)",
                )
        if self.fault_end_s < self.fault_start_s:
            _fail("fault_end_s", self.fault_end_s, f"≥ fault_start_s = {self.fault_start_s}")
        return self

    # ---- derived ---------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """The control period T = 1/rate [s]."""
        return 1.0 / self.rate_hz

    @property
    def delay_samples(self) -> int:
        return delay_samples(self.delay_ms * 1e-3, self.dt)

    @property
    def samples(self) -> int:
        return max(1, round(self.duration_s * self.rate_hz))

    @property
    def controller_spec(self) -> registry.ControllerSpec:
        return registry.resolve(self.controller)

    @property
    def controller_label(self) -> str:
        """The controller's name in tables, figures and titles."""
        return self.controller_spec.label

    def plant_overrides(self) -> dict[str, float]:
        """The constants to write into the model (``twin.load_model``'s keywords): those set, and
        the ladder's terms that are on (off, the model is the ideal plant as it stands)."""
        return {
            name: value
            for name in PLANT_FIELDS
            if (value := getattr(self, name)) is not None and not (quantity(name).ladder and value == _OFF[name])
        }

    def as_dict(self) -> dict[str, Any]:
        return self.model_dump()

    def get(self, key: str) -> Any:
        """A setting by the name ``with_overrides`` takes (``controller.KEY`` included); its
        type is the field's (or the controller parameter's)."""
        name = ALIASES.get(key, key)
        if name.startswith(CONTROLLER_PREFIX):
            return self.controller_params[_param_key(self, name)]
        if name not in RunConfig.model_fields:
            raise ConfigError(f"unknown setting {key!r}; allowed: {_allowed()}")
        return getattr(self, name)

    # ---- the one way in --------------------------------------------------------------------
    def with_overrides(self, overrides: Mapping[str, Any]) -> RunConfig:
        """A copy with ``overrides`` applied.

        Keys are field names, ``ALIASES``, or ``controller.KEY`` for the controller's own
        parameters (``controller_params`` takes a whole table).  Values are typed, or text as
        ``--set key=value`` gives them.  Naming another controller starts its parameters from
        its own defaults.
        """
        data = self.model_dump()
        controller = overrides.get("controller", data["controller"])
        if controller != data["controller"]:
            data["controller_params"] = {}
        params = dict(data["controller_params"])
        for key, value in overrides.items():
            name = ALIASES.get(key, key)
            if name.startswith(CONTROLLER_PREFIX):
                params[name[len(CONTROLLER_PREFIX) :]] = value
            elif name == "controller_params":
                if not isinstance(value, Mapping):
                    raise ConfigError(f"controller_params = {value!r}: must be a table of the controller's settings")
                params.update(value)
            elif name not in RunConfig.model_fields:
                raise ConfigError(
                    f"unknown setting {key!r}; {_own_parameter(key, controller) or 'allowed: ' + _allowed()}"
                )
            elif isinstance(value, str) and name != "controller":
                data[name] = parse_text(RunConfig, name, value)
            else:
                data[name] = value
        data["controller"] = controller
        if any(isinstance(v, str) for v in params.values()):
            schema = registry.resolve(controller).params
            params = {
                k: parse_text(schema, k, v, CONTROLLER_PREFIX)
                if isinstance(v, str) and k in schema.model_fields and _text_needs_parsing(schema, k)
                else v
                for k, v in params.items()
            }
        data["controller_params"] = params
        return validated(data)

    def applicable(self, overrides: Mapping[str, Any]) -> dict[str, Any]:
        """``overrides`` without the ``controller.KEY`` entries that the controller they would
        apply to does not have (a variant's λ means nothing to PIV)."""
        controller = overrides.get("controller", self.controller)
        spec = registry.resolve(controller)
        return {
            key: value
            for key, value in overrides.items()
            if not ALIASES.get(key, key).startswith(CONTROLLER_PREFIX)
            or spec.accepts(ALIASES.get(key, key)[len(CONTROLLER_PREFIX) :])
        }

    def with_applicable(self, overrides: Mapping[str, Any]) -> RunConfig:
        """This configuration with those of ``overrides`` that apply to it (:meth:`applicable`)."""
        return self.with_overrides(self.applicable(overrides))


def validated(data: Mapping[str, Any]) -> RunConfig:
    """A RunConfig from typed values, or a ConfigError naming each bad field."""
    try:
        return RunConfig.model_validate(dict(data))
    except ValidationError as error:
        raise config_error(error) from None


def _own_parameter(key: str, controller: str) -> str:
    """Where ``key`` goes if it is the controller's own parameter, not a run setting ("" if not)."""
    try:
        fields = registry.resolve(controller).params.model_fields
    except ConfigError:  # the controller's own error comes when it is checked
        return ""
    if key not in fields:
        return ""
    return (
        f"it is a parameter of {controller}: set it as {CONTROLLER_PREFIX}{key} "
        f"(in Python: controller_params={{{key!r}: …}})"
    )


def _text_needs_parsing(schema: type[BaseModel], key: str) -> bool:
    return schema.model_fields[key].annotation is not str


def _param_key(config: RunConfig, name: str) -> str:
    key = name[len(CONTROLLER_PREFIX) :]
    if key not in config.controller_params:
        raise ConfigError(
            f"{name!r}: not a parameter of controller {config.controller!r}; its parameters: "
            f"{', '.join(config.controller_params) or 'none'}"
        )
    return key


def _allowed() -> str:
    return ", ".join(sorted(set(RunConfig.model_fields) | set(ALIASES))) + ", controller.KEY"


def _fail(name: str, value: object, allowed: str) -> NoReturn:
    raise ValueError(f"{name} = {value!r}: must be {allowed}")


def schema() -> dict[str, Any]:
    """The JSON Schema of a settings file (``maglev config --schema``)."""
    return RunConfig.model_json_schema()


#: the largest settings file read [bytes]: every setting with a comment fits in a few kB
MAX_SETTINGS_FILE_BYTES = 1_000_000


def load_settings_file(path: str) -> dict[str, Any]:
    """Run settings from a TOML or JSON file: a table of RunConfig fields (or their aliases),
    and optionally a ``[controller]`` table: ``name`` and the controller's parameters.  A file
    that is not UTF-8 text, larger than ``MAX_SETTINGS_FILE_BYTES`` or nested deeper than its
    parser recurses is a ConfigError naming it."""
    import json
    import tomllib
    from pathlib import Path

    file = Path(path)
    kind = "JSON" if file.suffix.lower() == ".json" else "TOML"
    try:
        with file.open("rb") as stream:
            raw = stream.read(MAX_SETTINGS_FILE_BYTES + 1)
    except OSError as error:
        raise ConfigError(f"--config {path!r}: cannot read it ({error.strerror})") from None
    if len(raw) > MAX_SETTINGS_FILE_BYTES:
        raise ConfigError(
            f"--config {path!r}: larger than {MAX_SETTINGS_FILE_BYTES:,} bytes; a settings file is a few kB"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ConfigError(f"--config {path!r}: not UTF-8 text (byte {error.start}); save it as UTF-8 {kind}") from None

    def unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        keys = [key for key, _ in pairs]
        twice = next((key for key in keys if keys.count(key) > 1), None)
        if twice is not None:  # JSON keeps the last silently; TOML refuses: so do we
            raise ConfigError(f"--config {path!r}: the key {twice!r} is given twice: give each setting once")
        return dict(pairs)

    try:
        data = json.loads(text, object_pairs_hook=unique) if kind == "JSON" else tomllib.loads(text)
    except ConfigError:
        raise
    except (ValueError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"--config {path!r}: not valid {kind} ({error})") from None
    except RecursionError:
        raise ConfigError(f"--config {path!r}: nested too deeply to be a table of settings") from None
    if not isinstance(data, dict):
        raise ConfigError(f"--config {path!r}: must hold a table of settings, not {type(data).__name__}")
    controller = data.pop("controller", None)
    if isinstance(controller, dict):
        controller = dict(controller)
        if "name" in controller:
            data["controller"] = controller.pop("name")
        data |= {CONTROLLER_PREFIX + key: value for key, value in controller.items()}
    elif controller is not None:
        data["controller"] = controller
    nested = [key for key, value in data.items() if isinstance(value, (dict, list))]
    if nested:
        raise ConfigError(f"--config {path!r}: {nested[0]!r} must be a single value, not a table or list")
    # every value checked here, on its own file's terms: an option that overrides one later must
    # not hide that the file is wrong (the controller's parameters need the file to name it)
    own = data if "controller" in data else {k: v for k, v in data.items() if not k.startswith(CONTROLLER_PREFIX)}
    try:
        RunConfig(force=True).with_overrides(own)
    except ConfigError as error:
        raise ConfigError(f"--config {path!r}: {error}") from None
    return data
