"""``maglev/Levitation-v0``: the twin as a Gymnasium environment.

One step is one control period of the run loop, driven through ``sim.stepper.LoopStepper``
(``sim.loop.simulate``'s order and status rules), at t_k = k·T:

    observe   y_k = sensor(x_b(t_k)),  I_m,k = current sensor(I(t_k))   (noise, 12-bit ADC)
    act       u_k → command delay → PI current loop (current action only) → amplifier (±24 V)
              → MuJoCo with the electromagnet plugin over [t_k, t_k+1)

Spaces (float32; ``legacy`` observation and ``physical`` action: float64, as they were):

    action       ``action_units="normalized"`` (default): a ∈ [−1, 1], the command u_k = c + h·a on
                 its range: I_cmd ∈ [0, 3] A (``action="current"``) or V ∈ [−24, 24] V (``"voltage"``);
                 ``"physical"``: u_k itself; beyond the range, the current loop or the amplifier
                 clips it, as in a run
    observation  ``maglev.gym.observation``: by default the last frames of the readings and
                 commands, scaled by declared constants; ``"legacy"``: (y_k [m], I_m,k [A], r_k [m],
                 u_{k−1} [A or V]), the measured gap, the measured current, the reference and the
                 previous command (at reset: the command that holds the plant, I_c0 or R·I_c0
                 levitating, 0 on the post), which ``measurement`` always is

Reward: ``maglev.gym.reward`` (e = r − x_b on the true gap).  Termination: the twin reports
the ball lost (``sim.status``: ``ball_dropped``, ``hit_magnet``, ``diverged``); a ball that
starts on the post may rest there until the reference has been more than 1 mm above it for
1 s.  Truncation: after ``EnvOptions.episode_steps`` steps (and the registered ``TimeLimit``
at the same step).

Seeding: ``reset(seed=…)`` seeds ``np_random``, and every draw of the episode comes from it
in a fixed order (set-point, start, the four plant constants, noise, added delay, the
sensor's noise seed, then the start's velocity and the sensor's gain and offset), each drawn
whether or not it is used: the same seed gives the same
episode, and switching one randomisation on leaves the others' draws unchanged.  The draws are
``draw_episode``'s, and an episode's start ``start_episode``'s: the vector environment
(``maglev.gym.vector``) resets its members in place through the same two.

``reset(options=…)`` fixes this episode's ``setpoint_mm`` (or the pattern's centre),
``initial`` state, or levitating ``initial_gap_mm``, after the draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypedDict, overload

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from maglev.controllers.current import CurrentLoop
from maglev.gym.observation import HistoryObserver
from maglev.gym.options import PLANT_FRACTIONS, SENSOR_DRAWS, EnvOptions, highest_gap_mm
from maglev.sim.build import design_plant
from maglev.sim.config import RunConfig
from maglev.sim.loop import start_at_rest
from maglev.sim.runner import reference_m
from maglev.sim.status import RunStatus
from maglev.sim.stepper import LoopStepper
from maglev.twin.model import load_model
from maglev.twin.params import PlantParams
from maglev.twin.plant import Plant
from maglev.twin.sensor import QUANSER_SENSITIVITY_M_PER_V, SensorParams

if TYPE_CHECKING:
    from maglev.gym.render import FrameRenderer, MeshcatView

#: The keys ``reset(options=…)`` accepts.
RESET_OPTIONS = ("setpoint_mm", "initial", "initial_gap_mm")


_OK = RunStatus.OK  # compared by identity on every step (RunStatus.ok is a property call)


class EpisodeStart(TypedDict, total=False):
    """An episode's set-point [mm] and start (``initial``, and ``initial_gap_mm`` when
    ``reset(options=…)`` gives it): the draws, then ``reset``'s options."""

    setpoint_mm: float
    initial: str
    initial_gap_mm: float


class LevitationEnv(gymnasium.Env):
    """The Quanser MAGLEV twin, one control period per step (module docstring).

    Parameters
    ----------
    render_mode : None, ``"rgb_array"`` (MuJoCo frames) or ``"human"`` (meshcat on loopback).
    options : an ``EnvOptions``; or its fields as keywords (what ``gymnasium.make`` passes).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 1000}
    action_space: spaces.Box
    observation_space: spaces.Box

    def __init__(self, render_mode: str | None = None, options: EnvOptions | None = None, **fields: Any):
        if options is not None and fields:
            raise TypeError("LevitationEnv: give options or its fields as keywords, not both")
        self.options = options if options is not None else EnvOptions(**fields)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: must be None or one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        o = self.options
        # one frame per step: RecordVideo and friends play it back in real time
        self.metadata = {**type(self).metadata, "render_fps": o.rate_hz}
        self._nominal_model = load_model(**o.model_terms)  # the episodes' plant: the ideal one, or a rung
        self._design = design_plant(o.rate_hz)
        self._current_loop = self._design.current_loop() if o.action == "current" else None
        self._action_low, self._action_high = o.action_limits
        self._action_scale = o.action_scale
        self._action_range = self._action_high - self._action_low
        self._reward, self._lost_reward = o.reward, o.reward.lost  # read on every step
        self._normalized = o.action_units == "normalized"
        self._action_centre = (self._action_low + self._action_high) / 2
        self._action_half = self._action_range / 2
        if self._normalized:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        else:
            self.action_space = spaces.Box(self._action_low, self._action_high, shape=(1,), dtype=np.float64)
        travel = self._design.params.travel_m
        legacy = _observation_space(
            travel, self._design.params.sense_resistance_ohm, self._action_low, self._action_high
        )
        self._observer: HistoryObserver | None = None
        if o.observation.kind == "legacy":
            self.observation_space = legacy
        else:
            self._observer = HistoryObserver(o.observation, travel, o.dt, (self._action_low, self._action_high))
            low, high = self._observer.bounds((legacy.low[0], legacy.high[0]), (legacy.low[1], legacy.high[1]), travel)
            self.observation_space = spaces.Box(
                np.array(low, dtype=np.float32), np.array(high, dtype=np.float32), dtype=np.float32
            )
        self._plant: Plant | None = None
        self._plant_key: tuple[tuple[float, ...] | None, SensorParams] | None = None
        self._stepper: LoopStepper | None = None
        self._frames: FrameRenderer | None = None
        self._view: MeshcatView | None = None

    # ---- episodes --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        o = self.options
        episode = draw_episode(o, self._design.params, self.np_random, checked_start(o, options))
        plant = self._plant_for(episode.constants, episode.sensor, episode.sensor_seed)
        self._reference = episode_reference(o, episode.setpoint_mm, episode.initial, plant.params.travel_m)
        start_episode(plant, self._current_loop, episode)
        delay = episode.command_delay_samples
        self._stepper = LoopStepper(plant, self._current_loop, delay)
        self._k = 0
        y, i_m = self._stepper.observe(self._reference[0])
        self._last = (y, i_m, self._reference[0], self._stepper.held_command)
        if self._observer is not None:
            self._observer.reset(y, i_m, self._stepper.held_command, delay)
        info = self._info() | episode_info(episode, plant)
        if self.render_mode == "human":
            self._draw(force=True, restart=True)
        return self._observation(), info

    def step(self, action):
        stepper = self._stepper
        if stepper is None:
            raise RuntimeError("LevitationEnv.step() before reset()")
        if self._k >= self.options.episode_steps:
            raise RuntimeError(f"LevitationEnv.step(): the episode was truncated after {self._k} steps; reset()")
        try:  # one number, in an array of the action space's shape (1,)
            if len(action) != 1:
                raise TypeError
            command = float(action[0])
        except (TypeError, ValueError):
            raise ValueError(
                f"LevitationEnv.step(action={action!r}): the action must be an array of shape (1,), "
                f"as action_space {self.action_space} is"
            ) from None
        if self._normalized:
            command = self._action_centre + self._action_half * command
        plant, reward = stepper.plant, self._lost_reward
        # the raw command goes in, as a controller's does in the run loop: the current loop clamps
        # it to 0–3 A, the amplifier to its rail, and a non-finite one ends the run, unstepped
        stepper.act(command)
        u = (
            self._action_low
            if command < self._action_low
            else self._action_high
            if command > self._action_high
            else command
        )
        if stepper.status is _OK:
            self._k += 1
            ref = self._reference[self._k]
            y, i_m = stepper.observe(ref)
            if stepper.status is _OK:
                reward = self._reward(
                    ref - plant.gap_m, u / self._action_scale, (u - self._last[3]) / self._action_range
                )
            if stepper.status is not RunStatus.DIVERGED:  # a non-finite state: the last readings stand
                self._last = (y, i_m, ref, u)
                if self._observer is not None:
                    self._observer.push(y, i_m, u)
        terminated = stepper.status is not _OK
        truncated = not terminated and self._k >= self.options.episode_steps
        info = self._info()
        if self.render_mode == "human":
            self._draw()
        return self._observation(), reward, terminated, truncated, info

    def _observation(self) -> np.ndarray:
        if self._observer is None:
            return np.array(self._last, dtype=np.float64)
        return np.array(self._observer.observe(self._reference, self._k, self.plant.velocity_m_s), dtype=np.float32)

    @property
    def measurement(self) -> tuple[float, float, float, float]:
        """(y_k [m], I_m,k [A], r_k [m], u_{k−1} [A or V]): the rig's readings of the present step
        in SI units, whatever the observation (the ``legacy`` observation is exactly this)."""
        return self._last

    def to_action(self, command: float) -> np.ndarray:
        """The action that sends ``command`` [A or V] in this environment's ``action_units``."""
        if self._normalized:
            return np.array([(command - self._action_centre) / self._action_half])
        return np.array([command])

    def _info(self) -> dict[str, Any]:
        stepper, plant = self._stepper, self.plant
        if stepper is None:
            raise RuntimeError("LevitationEnv before reset()")
        gap, _, current = plant.state()
        return status_info(stepper.time_s, gap, current, stepper.status, stepper.message)

    def _plant_for(self, constants: dict[str, float] | None, sensor: SensorParams, seed: int) -> Plant:
        """The episode's plant: the one in hand if its model and sensor are the same (an MjData
        costs ~0.4 ms), otherwise a new one on the nominal or a freshly compiled model."""
        key = (None if constants is None else tuple(constants.values()), sensor)
        if self._plant is None or key != self._plant_key:
            model = self._nominal_model if constants is None else load_model(**constants, **self.options.model_terms)
            self._plant = Plant(self.options.dt, model=model, sensor=sensor, seed=seed)
            self._plant_key = key
        return self._plant

    # ---- what a user or a policy may read --------------------------------------------------
    @property
    def plant(self) -> Plant:
        """The twin of the current episode."""
        if self._plant is None:
            raise RuntimeError("LevitationEnv.plant before reset()")
        return self._plant

    @property
    def stepper(self) -> LoopStepper:
        """The run loop's tick of the current episode (``sim.stepper.LoopStepper``)."""
        if self._stepper is None:
            raise RuntimeError("LevitationEnv.stepper before reset()")
        return self._stepper

    @property
    def episode_reference_m(self) -> list[float]:
        """The current episode's reference r[0 … episode_steps] [m] (read-only by convention)."""
        return self._reference

    @property
    def observer(self) -> HistoryObserver | None:
        """The history observation's observer (None for ``legacy``)."""
        return self._observer

    @property
    def current_loop(self):
        """The PI current loop the action goes through (None for ``action="voltage"``)."""
        return self._current_loop

    @property
    def viewer(self):
        """The meshcat view of ``render_mode="human"`` (``maglev.gym.render.MeshcatView``; None
        before the first reset, after ``close()``, or in another mode)."""
        return self._view

    @property
    def viewer_url(self) -> str | None:
        """The meshcat page of ``render_mode="human"`` (None when there is no viewer)."""
        return self._view.url if self._view is not None else None

    @property
    def reference_m(self) -> float:
        """r_k, the reference of the present step [m]."""
        if self._stepper is None:
            raise RuntimeError("LevitationEnv.reference_m before reset()")
        return self._reference[self._k]

    @property
    def nominal_params(self) -> PlantParams:
        """The nominal model's constants: what the current loop and every controller are designed on."""
        return self._design.params

    @property
    def dt(self) -> float:
        """The control period T [s]."""
        return self.options.dt

    # ---- rendering -------------------------------------------------------------------------
    def render(self):
        """``rgb_array``: the present frame (H×W×3 uint8); ``human``: draws the scene now."""
        if self.render_mode is None or self._plant is None:
            return None
        if self.render_mode == "rgb_array":
            if self._frames is None:
                from maglev.gym.render import FrameRenderer

                self._frames = FrameRenderer(self.options.render_width_px, self.options.render_height_px)
            return self._frames.render(self._plant.gap_m)
        self._draw(force=True)
        return None

    def _draw(self, force: bool = False, restart: bool = False) -> None:
        """The meshcat scene at this step (``human``), started with the first episode."""
        if self._view is None:
            from maglev.gym.render import MeshcatView

            self._view = MeshcatView(self.options.rate_hz)
        if restart:
            self._view.restart_clock()
        plant = self.plant
        self._view.draw(self._k, plant.gap_m, self._reference[self._k], plant.current_A, force)

    def close(self):
        """Stops the meshcat server (``human``) and frees the renderer (``rgb_array``)."""
        if self._view is not None:
            self._view.close()
            self._view = None
        if self._frames is not None:
            self._frames.close()
            self._frames = None
        super().close()


def levitation_env(env: gymnasium.Env) -> LevitationEnv:
    """``env.unwrapped``, the ``LevitationEnv`` under any wrappers (TypeError if it is none)."""
    raw = env.unwrapped
    if not isinstance(raw, LevitationEnv):
        raise TypeError(f"{type(raw).__name__} is not a maglev LevitationEnv")
    return raw


@dataclass(frozen=True)
class Episode:
    """One episode's draws (the module docstring's order), ``reset``'s options applied: what a
    ``LevitationEnv`` and a member of the vector environment start from."""

    setpoint_mm: float
    initial: str
    start_gap_mm: float
    start_velocity_m_s: float
    #: the plant's constants where a randomisation varies them (None: the nominal model)
    constants: dict[str, float] | None
    noise_std_mm: float
    sensor: SensorParams
    sensor_seed: int
    command_delay_samples: int


def draw_episode(
    options: EnvOptions, nominal: PlantParams, rng: np.random.Generator, start: EpisodeStart | None = None
) -> Episode:
    """The episode ``rng`` gives next: every draw in a fixed order, used or not (module
    docstring), then ``start`` (``reset(options=…)``, checked) over the drawn set-point and start."""
    o = options
    u_setpoint, u_start = rng.uniform(), rng.uniform(-1.0, 1.0)
    u_plant = rng.uniform(-1.0, 1.0, len(PLANT_FRACTIONS))
    u_noise, u_delay = rng.uniform(), rng.uniform()
    sensor_seed = int(rng.integers(2**63))
    u_velocity = rng.uniform(-1.0, 1.0)
    u_sensor = rng.uniform(-1.0, 1.0, len(SENSOR_DRAWS))

    low, high = o.setpoint_mm
    episode: EpisodeStart = {"setpoint_mm": low + (high - low) * u_setpoint, "initial": o.initial}
    if start:
        episode |= start
    setpoint_mm, initial = episode["setpoint_mm"], episode["initial"]
    dr = o.randomization
    constants = (
        {
            name: getattr(nominal, name) * (1.0 + getattr(dr, fraction) * u)
            for (name, fraction), u in zip(PLANT_FRACTIONS.items(), u_plant.tolist())
        }
        if dr.varies_plant
        else None
    )
    noise_mm = (
        o.noise_std_mm
        if dr.noise_std_mm is None
        else dr.noise_std_mm[0] + (dr.noise_std_mm[1] - dr.noise_std_mm[0]) * u_noise
    )
    added_delay = min(math.floor(u_delay * (o.max_added_delay_samples + 1)), o.max_added_delay_samples)
    sensor_u = dict(zip(SENSOR_DRAWS, u_sensor.tolist()))
    sensor = SensorParams(
        sensitivity_m_per_V=QUANSER_SENSITIVITY_M_PER_V
        * (1.0 + dr.sensor_gain_fraction * sensor_u["sensitivity_m_per_V"]),
        offset_m=dr.sensor_offset_mm * 1e-3 * sensor_u["offset_m"],
        noise_std_m=noise_mm * 1e-3,
        ideal=o.ideal_sensor,
        **o.sensor_terms,
    )
    return Episode(
        setpoint_mm=setpoint_mm,
        initial=initial,
        start_gap_mm=episode.get("initial_gap_mm", setpoint_mm + o.initial_offset_mm * u_start),
        start_velocity_m_s=o.initial_velocity_mm_s * 1e-3 * u_velocity,
        constants=constants,
        noise_std_mm=noise_mm,
        sensor=sensor,
        sensor_seed=sensor_seed,
        command_delay_samples=o.command_delay_samples + added_delay,
    )


def start_episode(plant: Plant, current_loop: CurrentLoop | None, episode: Episode) -> None:
    """Put ``plant`` (its sensor's noise reseeded) and ``current_loop`` where ``episode`` starts
    (``sim.loop.start_at_rest``, as a run's ``prepare`` does, then the drawn velocity)."""
    start_at_rest(plant, current_loop, episode.initial, episode.start_gap_mm * 1e-3, seed=episode.sensor_seed)
    if episode.initial != "post" and episode.start_velocity_m_s:
        plant.data.qvel[plant.velocity_index] = episode.start_velocity_m_s
        mujoco.mj_forward(plant.model, plant.data)


def episode_info(episode: Episode, plant: Plant) -> dict[str, Any]:
    """What ``reset``'s info adds to a step's: the episode drawn, and where its plant starts."""
    params = plant.params
    return {
        "setpoint_m": episode.setpoint_mm * 1e-3,
        "initial": episode.initial,
        "initial_gap_m": plant.gap_m,
        "initial_velocity_m_s": plant.velocity_m_s,
        "noise_std_m": episode.noise_std_mm * 1e-3,
        "command_delay_samples": episode.command_delay_samples,
        "sensor_seed": episode.sensor_seed,
        "plant": {
            "mass_kg": params.mass_kg,
            "km": params.km,
            "coil_resistance_ohm": params.coil_resistance_ohm,
            "inductance_H": params.inductance_H,
        },
        "sensor": {"sensitivity_m_per_V": episode.sensor.sensitivity_m_per_V, "offset_m": episode.sensor.offset_m},
    }


def status_info(time_s: float, gap_m: float, current_A: float, status: RunStatus, message: str) -> dict[str, Any]:
    """A step's info: t_k [s], the true gap [m] and current [A], the status (and, once the ball
    is lost, the message saying how)."""
    info = {"time_s": time_s, "gap_m": gap_m, "current_A": current_A, "status": status.value}
    if status is not _OK:
        info["message"] = message
    return info


@overload
def episode_reference(options: EnvOptions, setpoint_mm: float, initial: str, travel_m: float) -> list[float]: ...
@overload
def episode_reference(
    options: EnvOptions, setpoint_mm: float, initial: str, travel_m: float, out: np.ndarray
) -> np.ndarray: ...
def episode_reference(
    options: EnvOptions, setpoint_mm: float, initial: str, travel_m: float, out: np.ndarray | None = None
) -> list[float] | np.ndarray:
    """r_0 … r_N: the scenarios' reference (``sim.runner.reference_m``) for this episode, as a
    list (what one environment indexes), or written into ``out`` (a row of the vector
    environment's array) and returned.

    Levitating at a set-point, the reference is the set-point throughout: that is what
    ``reference_m`` gives (a slew from the target to itself), without its per-sample loop,
    which would cost a short episode more than its steps."""
    steps = options.episode_steps + 1
    if options.task == "setpoint" and initial == "levitating":
        if out is None:
            return [setpoint_mm * 1e-3] * steps
        out.fill(setpoint_mm * 1e-3)
        return out
    run = RunConfig(
        reference=options.task,
        setpoint_mm=setpoint_mm,
        initial=initial,
        slew_mm_s=options.slew_mm_s,
        rate_hz=options.rate_hz,
        duration_s=steps / options.rate_hz,
    )
    samples = reference_m(run, travel_m)[0]
    if out is None:
        return samples.tolist()
    out[:] = samples
    return out


def _observation_space(
    travel_m: float, sense_resistance_ohm: float, action_low: float, action_high: float
) -> spaces.Box:
    """Every reading the sensor chain can give (the ADC's range), the reference within the
    travel and the previous action within its own range."""
    sensor = SensorParams()
    counts_low, counts_high = -(2 ** (sensor.adc_bits - 1)), 2 ** (sensor.adc_bits - 1) - 1
    volts_low, volts_high = counts_low * sensor.lsb_V, counts_high * sensor.lsb_V
    k = sensor.sensitivity_m_per_V
    low = [travel_m - k * volts_high, volts_low / sense_resistance_ohm, 0.0, action_low]
    high = [travel_m - k * volts_low, volts_high / sense_resistance_ohm, travel_m, action_high]
    return spaces.Box(np.array(low), np.array(high), dtype=np.float64)


def checked_start(options: EnvOptions, overrides: dict[str, Any] | None) -> EpisodeStart:
    """``reset(options=…)``, checked as the environment's own fields are."""
    if not overrides:
        return EpisodeStart()
    unknown = sorted(set(overrides) - set(RESET_OPTIONS))
    if unknown:
        raise ValueError(f"reset(options=…): unknown key(s) {unknown}; allowed: {', '.join(RESET_OPTIONS)}")
    values = dict(overrides)
    for key in ("setpoint_mm", "initial_gap_mm"):
        if key in values and (isinstance(values[key], bool) or not isinstance(values[key], (int, float))):
            raise ValueError(f"reset(options=…): {key} = {values[key]!r}: must be a number [mm]")
    try:
        checked = EnvOptions(
            task=options.task,
            setpoint_mm=values.get("setpoint_mm", options.setpoint_mm),
            initial=values.get("initial", options.initial),
            initial_offset_mm=0.0 if "initial_gap_mm" in values else options.initial_offset_mm,
        )
    except ValueError as error:
        raise ValueError(f"reset(options=…): {error}") from None
    episode = EpisodeStart()
    if "setpoint_mm" in values:
        episode["setpoint_mm"] = checked.setpoint_mm[0]
    if "initial" in values:
        episode["initial"] = values["initial"]
    if "initial_gap_mm" in values:
        gap, top = values["initial_gap_mm"], highest_gap_mm()
        if not 0 < gap <= top:
            raise ValueError(f"reset(options=…): initial_gap_mm = {gap!r}: must be in (0, {top:g}] mm")
        episode["initial_gap_mm"] = float(gap)
    return episode
