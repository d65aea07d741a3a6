"""The plant as the control computer sees it: MuJoCo physics, amplifier and sensors.

One call of :meth:`Plant.step` is one control period: the amplifier's voltage is held
(zero-order hold) while MuJoCo advances ``nstep = T_s/h`` physics steps with ``mj_step``.
All plant state (gap, velocity, coil current) lives in ``mjData``, so copying or resetting
the data copies or resets the plant; only the sensor's noise generator lives here.

A state MuJoCo cannot integrate (a position, velocity or acceleration that is not finite or
beyond ``mjMAXVAL``: a huge force, a singular pull) is not a state at all: ``mj_step`` warns
(``mjWARN_BADQPOS``, ``mjWARN_BADQVEL``, ``mjWARN_BADQACC``) and resets the whole ``mjData``
to the model's initial state, the ball teleported back onto its post.  :func:`state_reset`
reads those warnings' counters (and clears them); a run takes the reset as its loss
(``sim.status``: diverged).
"""

from __future__ import annotations

import enum
import math

import mujoco
import numpy as np

from maglev.twin.contact import ContactGate
from maglev.twin.model import load_model
from maglev.twin.params import BALL_BODY, COIL_ACTUATOR, GAP_JOINT, PlantParams
from maglev.twin.sensor import CurrentSensor, PositionSensor, SensorParams


class PlantStatus(enum.StrEnum):
    """The plant's own state: the ball resting on the post, levitating, fallen back onto the
    post after flying, against the magnet face, or a state that is not finite.

    ``Plant.status`` tells all but ``BALL_DROPPED`` from the state alone; that one needs the
    ball's history (``sim.status.BallMonitor``).  A run's outcome is ``sim.status.RunStatus``.
    """

    RESTING = "resting"
    LEVITATING = "levitating"
    BALL_DROPPED = "ball_dropped"
    HIT_MAGNET = "hit_magnet"
    DIVERGED = "diverged"


#: MuJoCo's warnings after which ``mj_step`` has reset the whole ``mjData`` (module docstring)
STATE_RESET_WARNINGS = (
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQACC),
)


def state_reset(data: mujoco.MjData) -> tuple[int, int] | None:
    """(warning, the DOF or coordinate it names) if ``mj_step`` has reset ``data`` since the
    counters were last cleared, else None; the counters are cleared either way, so that the
    next reset is seen (and warned of) too."""
    counts = data.warning.number
    found = None
    for kind in STATE_RESET_WARNINGS:
        if counts[kind]:
            found = found or (kind, int(data.warning.lastinfo[kind]))
            counts[kind] = 0
    return found


def reset_text(kind: int, index: int) -> str:
    """MuJoCo's own words for a state reset (``mju_warningText``), of DOF or coordinate ``index``."""
    return mujoco.mju_warningText(kind, index)


def steps_per_period(control_period_s: float, timestep_s: float) -> int:
    """n = T_s/h; an error unless the control period is a whole number of physics steps."""
    if not (math.isfinite(control_period_s) and control_period_s > 0):
        raise ValueError(f"control_period_s = {control_period_s!r}: must be a number > 0 s")
    n = round(control_period_s / timestep_s)
    if n < 1 or abs(n * timestep_s - control_period_s) > 1e-9 * control_period_s:
        raise ValueError(
            f"control_period_s = {control_period_s!r} s must be a whole multiple (≥ 1) of the "
            f"physics timestep {timestep_s!r} s"
        )
    return n


class Plant:
    """The MAGLEV with its amplifier and sensors, stepped one control period at a time.

    Parameters
    ----------
    control_period_s : T_s, a whole multiple of the model's timestep.
    model : a compiled MAGLEV model (default: ``load_model()``).
    sensor : settings of the position and current measurement chain.
    seed : seed of the sensor-noise generator.

    ``contact_gate`` (``twin.contact``) switches collision detection off for each period in
    which no contact is possible; a run with faults or external forces replaces it with one
    that bounds them.
    """

    def __init__(
        self,
        control_period_s: float = 1e-3,
        model: mujoco.MjModel | None = None,
        sensor: SensorParams = SensorParams(),
        seed: int = 0,
    ):
        self.model = load_model() if model is None else model
        self.data = mujoco.MjData(self.model)
        self.params = PlantParams.from_model(self.model)
        self.control_period_s = control_period_s
        self.nstep = steps_per_period(control_period_s, self.model.opt.timestep)
        self.voltage_limit_V = self.params.voltage_limit_V
        self.position_sensor = PositionSensor(sensor, self.params.travel_m, seed)
        self.current_sensor = CurrentSensor(sensor, self.params.sense_resistance_ohm)
        # addresses, looked up once by name
        joint = self.model.joint(GAP_JOINT)
        self._qpos = self.gap_index = int(joint.qposadr[0])
        self._qvel = self.velocity_index = int(joint.dofadr[0])
        actuator = self.model.actuator(COIL_ACTUATOR)
        self._actuator = self.actuator_index = int(actuator.id)
        self._act = self.current_index = int(self.model.actuator_actadr[actuator.id])
        self._ctrl = self.data.ctrl
        self._ball = self.ball_index = int(self.model.body(BALL_BODY).id)
        self.on_post_gap_m = self.params.on_post_gap_m
        self.contact_gate = ContactGate(self.model, self.params, control_period_s)
        self.reset_on_post()

    # ---- reset -----------------------------------------------------------------------------
    def reset_on_post(self, seed: int | None = None) -> None:
        """Ball at rest on the post (x_b = T_b), coil off."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qpos] = self.params.travel_m
        self._finish_reset(seed)

    def reset_levitating(self, gap_m: float, seed: int | None = None) -> None:
        """Ball at rest at gap x_b0, in equilibrium: I = I_c0(x_b0), V = (R_c + R_s)·I_c0."""
        if not (0 < gap_m <= self.params.travel_m):
            raise ValueError(f"gap_m = {gap_m!r}: must be in (0, {self.params.travel_m}] m")
        mujoco.mj_resetData(self.model, self.data)
        current = self.params.equilibrium_current_A(gap_m)
        self.data.qpos[self._qpos] = gap_m
        self.data.act[self._act] = current
        self.data.ctrl[self._actuator] = self.params.resistance_ohm * current
        self._finish_reset(seed)

    def _finish_reset(self, seed: int | None) -> None:
        if seed is not None:
            self.position_sensor.reset(seed)
        mujoco.mj_forward(self.model, self.data)

    # ---- stepping --------------------------------------------------------------------------
    def saturate(self, voltage_V: float) -> float:
        """The amplifier: V = clip(V_cmd, −V_max, V_max)."""
        limit = self.voltage_limit_V
        return -limit if voltage_V < -limit else limit if voltage_V > limit else voltage_V

    def step(self, voltage_cmd_V: float) -> float:
        """Hold the amplifier's output for one control period; returns the voltage applied [V].

        If MuJoCo reset the state within the period, :func:`state_reset` of ``data`` says so."""
        voltage = self.saturate(voltage_cmd_V)
        self._ctrl[self._actuator] = voltage
        self.contact_gate.update(*self.state())
        mujoco.mj_step(self.model, self.data, self.nstep)
        return voltage

    def apply_force(self, force_N: float) -> None:
        """An external force on the ball along the gap axis (positive: down, away from the magnet).

        It stays applied until changed (``apply_force(0)`` removes it).
        """
        self.data.xfrc_applied[self._ball, 2] = -force_N

    # ---- readings, by name -----------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def state(self) -> tuple[float, float, float]:
        """(x_b [m], dx_b/dt [m/s], I [A]) read at once: what a loop reads every period."""
        data = self.data
        return float(data.qpos[self._qpos]), float(data.qvel[self._qvel]), float(data.act[self._act])

    @property
    def gap_m(self) -> float:
        """True air gap x_b between magnet face and ball [m]."""
        return float(self.data.qpos[self._qpos])

    @property
    def velocity_m_s(self) -> float:
        """dx_b/dt [m/s], positive downward."""
        return float(self.data.qvel[self._qvel])

    @property
    def current_A(self) -> float:
        """True coil current I [A] (the plugin's activation)."""
        return float(self.data.act[self._act])

    @property
    def force_N(self) -> float:
        """The magnetic force on the ball, upward [N]."""
        return float(-self.data.actuator_force[self._actuator])

    def measure_gap_m(self, gap_m: float | None = None) -> float:
        """The gap (``gap_m``, default the plant's own) as the position sensor and ADC report it [m]."""
        return self.position_sensor.measure(self.gap_m if gap_m is None else gap_m)

    def measure_current_A(self, current_A: float | None = None) -> float:
        """The current (``current_A``, default the coil's) as read across the sense resistor [A]."""
        return self.current_sensor.measure(self.current_A if current_A is None else current_A)

    # Contact is read off the gap itself: the slide joint's position is the distance from the
    # magnet face to the ball, and the post's top is at the travel.  (MuJoCo's contact list
    # describes the state before the last step, so it would report a strike one step late.)
    @property
    def touching_magnet(self) -> bool:
        """The ball is at (or, through soft contact, slightly past) the magnet face: x_b ≤ 0."""
        return self.gap_m <= 0.0

    @property
    def on_post(self) -> bool:
        """The ball rests on the post: x_b ≥ T_b − ``POST_TOLERANCE_M``."""
        return self.gap_m >= self.on_post_gap_m

    @property
    def status(self) -> PlantStatus:
        """DIVERGED, HIT_MAGNET, RESTING (on the post) or LEVITATING, from the present state."""
        if not self.state_finite:
            return PlantStatus.DIVERGED
        if self.touching_magnet:
            return PlantStatus.HIT_MAGNET
        return PlantStatus.RESTING if self.on_post else PlantStatus.LEVITATING

    @property
    def state_finite(self) -> bool:
        return bool(
            np.isfinite(self.data.qpos).all() and np.isfinite(self.data.qvel).all() and np.isfinite(self.data.act).all()
        )
