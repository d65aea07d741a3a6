"""N plants in one MuJoCo step: the twin's members side by side in one model.

One ball is one slide joint, so almost all of a one-ball ``mj_step`` is fixed overhead.  The
batch compiles ``models/maglev.xml`` N times into one ``MjModel`` (``MjSpec.attach``, member i
as ``m{i}/…`` in a frame 0.1 m from the last, so no member's geoms can reach another's), each
copy with its member's constants written in (``twin.model.model_spec``), and steps all of them
with one ``mj_step``.  The members' joints, actuators and plugin instances are independent,
and MuJoCo's RK4 works element-wise on them, so a member steps bit for bit as its own
one-ball model does.

The measurement chain and the amplifier are ``twin.sensor`` and ``Plant.saturate`` over arrays:

    V_i = clip(V_cmd,i, ±V_max,i)
    y_i = T_b,i − K_r,i·ADC_i((T_b,i − x_b,i − x_o,i)/K_s,i + n_i),   I_m,i = ADC_i(R_s,i·I_i)/R_s,i

with n_i member i's own seeded noise stream, drawn in the same blocks as ``PositionSensor``'s.

Contacts: the batch model never detects collisions.  Each member keeps its contact gate
(``twin.contact``): in a period where a member *could* touch the magnet or the post, that
member alone is stepped in its own one-ball model with collision detection on, from the same
state (time, q, q̇, activation, warm start, control, applied force), and its state is copied
back.  A member alone in consecutive periods already holds that state in its own data, so
only its control and force are copied in.  So a ball resting on its post costs only its own
contacts, and its trajectory is the single plant's, bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import mujoco
import numpy as np

from maglev.twin.contact import CONTACT_BIT
from maglev.twin.model import MODEL_PATH, model_spec
from maglev.twin.params import BALL_BODY, COIL_ACTUATOR, GAP_JOINT, PLUGIN_INSTANCE
from maglev.twin.plant import Plant
from maglev.twin.sensor import PositionSensor

#: MuJoCo's warning for a non-finite state, after which mj_step resets the whole mjData
_BAD_STATE = int(mujoco.mjtWarning.mjWARN_BADQACC)

#: Distance between neighbouring members [m]: far beyond any geom of the model (the coil's
#: radius is 32 mm), so no member's geoms can touch another's.
MEMBER_SPACING_M = 0.1


def member_prefix(index: int) -> str:
    """The name prefix of member ``index`` in the batch model (``m3/gap``)."""
    return f"m{index}/"


def batch_model(overrides: Sequence[Mapping[str, float]]) -> mujoco.MjModel:
    """One model of len(overrides) members, member i ``models/maglev.xml`` with ``overrides[i]`` written in."""
    if not overrides:
        raise ValueError("batch_model: a batch needs at least one member")
    first = model_spec(MODEL_PATH, **overrides[0])
    parent = mujoco.MjSpec()
    parent.compiler.autolimits = True
    parent.option.timestep = first.option.timestep
    parent.option.integrator = first.option.integrator
    parent.option.gravity = first.option.gravity
    for i, member in enumerate(overrides):
        frame = parent.worldbody.add_frame(pos=[MEMBER_SPACING_M * i, 0.0, 0.0])
        parent.attach(first if i == 0 else model_spec(MODEL_PATH, **member), frame=frame, prefix=member_prefix(i))
    model = parent.compile()
    model.opt.disableflags |= CONTACT_BIT
    return model


class BatchPlant:
    """N MAGLEV plants stepped together (module docstring).

    Parameters
    ----------
    members : one ``Plant`` per member, each on its own model (its constants), with its
        sensor, noise generator and contact gate; the batch takes their state as it is
        and, for contact periods, steps them.
    overrides : each member's model constants, as ``load_model`` took them (checked
        against the member's model).
    """

    def __init__(self, members: Sequence[Plant], overrides: Sequence[Mapping[str, float]]):
        if len(members) != len(overrides):
            raise ValueError(f"BatchPlant: {len(members)} members but {len(overrides)} sets of constants")
        self.members = list(members)
        self.n = n = len(self.members)
        self.model = batch_model(overrides)
        self.data = mujoco.MjData(self.model)
        periods = {p.control_period_s for p in self.members}
        if len(periods) != 1:
            raise ValueError(f"BatchPlant: the members' control periods differ: {sorted(periods)} s")
        self.control_period_s = periods.pop()
        self.nstep = self.members[0].nstep
        m = self.model
        self.gap_index = np.array([m.joint(member_prefix(i) + GAP_JOINT).qposadr[0] for i in range(n)])
        self.velocity_index = np.array([m.joint(member_prefix(i) + GAP_JOINT).dofadr[0] for i in range(n)])
        self.actuator_index = np.array([m.actuator(member_prefix(i) + COIL_ACTUATOR).id for i in range(n)])
        self.current_index = m.actuator_actadr[self.actuator_index].copy()
        self.ball_index = np.array([m.body(member_prefix(i) + BALL_BODY).id for i in range(n)])
        self._addresses = list(
            zip(
                self.gap_index.tolist(),
                self.velocity_index.tolist(),
                self.current_index.tolist(),
                self.actuator_index.tolist(),
                self.ball_index.tolist(),
            )
        )
        self._member_addresses = [
            (p.gap_index, p.velocity_index, p.current_index, p.actuator_index, p.ball_index) for p in self.members
        ]
        # the arrays _copy moves state between (a view of an MjData field is made on each attribute read)
        self._batch_views = _views(self.data)
        self._member_views = [_views(p.data) for p in self.members]
        #: members whose own data holds their state in the batch (stepped alone last period)
        self._in_step = np.zeros(n, dtype=bool)
        for name in ("gap_index", "velocity_index", "current_index", "actuator_index"):
            setattr(self, name, _as_slice(getattr(self, name)))
        for i, plant in enumerate(self.members):
            if _constants(m, member_prefix(i)) != _constants(plant.model, ""):
                raise ValueError(f"BatchPlant: member {i}'s model constants differ from the ones given for it")
        params = [p.params for p in self.members]
        self.travel_m = np.array([p.travel_m for p in params])
        self.resistance_ohm = np.array([p.resistance_ohm for p in params])
        self.voltage_limit_V = np.array([p.voltage_limit_V for p in params])
        self._minus_limit_V = -self.voltage_limit_V
        self.on_post_gap_m = np.array([p.on_post_gap_m for p in self.members])
        self.sensors = BatchSensors(self.members)
        self.gate = BatchContactGate([p.contact_gate for p in self.members])
        self.parked = np.zeros(n, dtype=bool)
        self.load_members()

    # ---- state -----------------------------------------------------------------------------
    def load_members(self, which: np.ndarray | None = None) -> None:
        """Copy the members' own state (``which`` of them, default all) into the batch."""
        for i in range(self.n) if which is None else np.flatnonzero(which).tolist():
            self._copy(i, to_member=False)
            self._copy_inputs(i, to_member=False)
            self._in_step[i] = False
        if which is None:
            self.data.time = self.members[0].data.time
            self.parked[:] = False
        else:
            self.parked &= ~which
        self.sensors.adopt(None if which is None else np.flatnonzero(which))
        self.gate.invalidate()
        mujoco.mj_forward(self.model, self.data)

    def _copy(self, i: int, to_member: bool) -> None:
        """The state of member i between its own data and the batch's: q, q̇, warm start and
        activation (with ``_copy_inputs`` and the time, ``mjSTATE_INTEGRATION``'s fields this
        model uses)."""
        q, v, a, _, _ = self._addresses[i]
        mq, mv, ma, _, _ = self._member_addresses[i]
        (bq, bv, bw, ba, _, _), (nq, nv, nw, na, _, _) = self._batch_views, self._member_views[i]
        if to_member:
            nq[mq], nv[mv], nw[mv], na[ma] = bq[q], bv[v], bw[v], ba[a]
        else:
            bq[q], bv[v], bw[v], ba[a] = nq[mq], nv[mv], nw[mv], na[ma]

    def _copy_inputs(self, i: int, to_member: bool) -> None:
        """Member i's control and applied force between its own data and the batch's."""
        _, _, _, u, b = self._addresses[i]
        _, _, _, mu, mb = self._member_addresses[i]
        (*_, bu, bf), (*_, nu, nf) = self._batch_views, self._member_views[i]
        if to_member:
            nu[mu], nf[mb] = bu[u], bf[b]
        else:
            bu[u], bf[b] = nu[mu], nf[mb]

    @property
    def gap_m(self) -> np.ndarray:
        """x_b of every member [m] (a copy)."""
        return self.data.qpos[self.gap_index]

    @property
    def velocity_m_s(self) -> np.ndarray:
        return self.data.qvel[self.velocity_index]

    @property
    def current_A(self) -> np.ndarray:
        return self.data.act[self.current_index]

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def apply_force(self, force_N: np.ndarray) -> None:
        """External forces along the gap axis, one per member (positive: down); none on a parked member."""
        force = -np.asarray(force_N, dtype=float)
        self.data.xfrc_applied[self.ball_index, 2] = np.where(self.parked, 0.0, force) if self.parked.any() else force

    # ---- stepping --------------------------------------------------------------------------
    def saturate(self, voltage_V: np.ndarray) -> np.ndarray:
        """The amplifiers: V = clip(V_cmd, −V_max, V_max) (NaN stays NaN)."""
        limit = self.voltage_limit_V
        return np.minimum(np.maximum(voltage_V, self._minus_limit_V), limit)

    def step(
        self,
        voltage_cmd_V: np.ndarray,
        active: np.ndarray | None = None,
        state: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Hold every amplifier's output for one period; returns the voltages applied [V].

        Members outside ``active`` (frozen: lost balls) are parked once, at rest on the post's
        side with the coil off and no force: from there they fall away from the magnet under
        gravity alone, so their state stays finite; their readings mean nothing.  ``state``: (gap, velocity,
        current) at the start of the period, if the caller has them already."""
        voltage = self.saturate(voltage_cmd_V)
        frozen = None if active is None or active.all() else ~active
        if frozen is not None:
            new = frozen & ~self.parked
            if new.any():
                self.park(new)
            voltage = np.where(frozen, 0.0, voltage)
        data = self.data
        data.ctrl[self.actuator_index] = voltage
        gap, velocity, current = state if state is not None else (self.gap_m, self.velocity_m_s, self.current_A)
        contact = self.gate.contact_possible(gap, velocity, current, frozen)
        alone: list[int] = np.flatnonzero(contact).tolist() if contact.any() else []
        for i in alone:  # contact periods: the member in its own model (module docstring)
            if not self._in_step[i]:  # its own data holds its state already if it was alone last period
                self.members[i].data.time = data.time
                self._copy(i, to_member=True)
            self._copy_inputs(i, to_member=True)
        resets = data.warning[_BAD_STATE].number
        mujoco.mj_step(self.model, data, self.nstep)
        if data.warning[_BAD_STATE].number != resets:
            raise FloatingPointError(
                "BatchPlant.step: a member's state became non-finite within a step and MuJoCo reset the "
                "whole batch; run these members alone (sim.runner.run)"
            )
        self._in_step[:] = False
        for i in alone:
            member = self.members[i]
            member.model.opt.disableflags &= ~CONTACT_BIT
            mujoco.mj_step(member.model, member.data, self.nstep)
            self._copy(i, to_member=False)
            self._in_step[i] = True
        return voltage

    def park(self, which: np.ndarray) -> None:
        """Members ``which`` at rest at the travel, coil off, no force (finite, out of everyone's way)."""
        self.parked |= which
        self._in_step &= ~which
        data = self.data
        gaps = data.qpos[self.gap_index]
        gaps[which] = self.travel_m[which]
        data.qpos[self.gap_index] = gaps
        for field, index in ((data.qvel, self.velocity_index), (data.act, self.current_index)):
            values = field[index]
            values[which] = 0.0
            field[index] = values
        ctrl = data.ctrl[self.actuator_index]
        ctrl[which] = 0.0
        data.ctrl[self.actuator_index] = ctrl
        data.xfrc_applied[self.ball_index[which], 2] = 0.0


class BatchSensors:
    """``twin.sensor``'s position and current chains over the members (module docstring)."""

    def __init__(self, members: Sequence[Plant]):
        positions = [p.position_sensor for p in members]
        currents = [p.current_sensor for p in members]
        self._positions = positions
        params = [s.params for s in positions]
        self.travel_m = np.array([s.travel_m for s in positions])
        self.offset_m = np.array([p.offset_m for p in params])
        self.sensitivity_m_per_V = np.array([p.sensitivity_m_per_V for p in params])
        self.readout_m_per_V = np.array([p.readout_m_per_V for p in params])
        self.ideal = np.array([p.ideal for p in params])
        self.all_ideal, self.any_ideal = bool(self.ideal.all()), bool(self.ideal.any())
        self.lsb_V = np.array([p.lsb_V for p in params])
        self.low = np.array([-(2 ** (p.adc_bits - 1)) for p in params], dtype=float)
        self.high = np.array([2 ** (p.adc_bits - 1) - 1 for p in params], dtype=float)
        self.noise_std_V = np.array([p.noise_std_m / p.sensitivity_m_per_V for p in params])
        self.noisy = np.flatnonzero(self.noise_std_V > 0)
        self._all_noisy = self.noisy.size == len(members)
        self.sense_resistance_ohm = np.array([c.sense_resistance_ohm for c in currents])
        self.current_ideal = np.array([c.params.ideal for c in currents])
        self._any_current_ideal = bool(self.current_ideal.any())
        block = PositionSensor._BLOCK
        self._noise = np.zeros((len(members), block))
        self._noisy_mask = self.noise_std_V > 0
        self._next = np.where(self._noisy_mask, block, 0)
        self.adopt()
        self._rows = np.arange(len(members))

    def adopt(self, which: Iterable[int] | None = None) -> None:
        """Members ``which`` (indices; all by default) go on with their sensors' noise streams
        as they stand: the block in hand, and the generator for the next."""
        block = self._noise.shape[1]
        for i in range(len(self._positions)) if which is None else which:
            sensor = self._positions[i]
            if not self._noisy_mask[i]:
                self._next[i] = 0
            elif sensor._next < len(sensor._noise):
                self._noise[i] = sensor._noise
                self._next[i] = sensor._next
            else:
                self._next[i] = block

    def _noise_V(self) -> np.ndarray:
        """One noise sample per member, from its own stream (a new block every 4096 samples)."""
        block = self._noise.shape[1]
        if (self._next[self.noisy] == block).any():
            for i in self.noisy[self._next[self.noisy] == block]:
                sensor = self._positions[i]
                self._noise[i] = sensor._rng.normal(0.0, sensor._noise_std_V, block)
                self._next[i] = 0
        value = self._noise[self._rows, self._next]
        if self._all_noisy:
            self._next += 1
        else:
            self._next[self.noisy] += 1
        return value

    def _adc(self, volts: np.ndarray) -> np.ndarray:
        counts = np.rint(volts / self.lsb_V)
        return np.minimum(np.maximum(counts, self.low), self.high) * self.lsb_V

    def measure_gap_m(self, gap_m: np.ndarray) -> np.ndarray:
        """The measured gaps [m] (the true gap for an ideal sensor, which draws no noise)."""
        if self.all_ideal:
            return gap_m.copy()
        raw = (self.travel_m - gap_m - self.offset_m) / self.sensitivity_m_per_V
        if self.noisy.size:
            raw = raw + self._noise_V()
        measured = self.travel_m - self.readout_m_per_V * self._adc(raw)
        return np.where(self.ideal, gap_m, measured) if self.any_ideal else measured

    def measure_current_A(self, current_A: np.ndarray) -> np.ndarray:
        r = self.sense_resistance_ohm
        measured = self._adc(r * current_A) / r
        return np.where(self.current_ideal, current_A, measured) if self._any_current_ideal else measured


class BatchContactGate:
    """``twin.contact.ContactGate.contact_possible`` over the members, from their own gates
    (the constants each gate derived: its lightest mass, external force and margin).

    The gate's bound holds over any horizon τ, not only one period: d = |ẋ_b|·τ + ½·a·τ²
    with the same a (the coil's current never leaves max(|I|, V_max/R), the ball does not
    come nearer than x_b/2, which is checked).  So the members are sorted once per ``every``
    periods with τ = every·T: one found safe over the whole horizon needs no look for that
    long; the others are decided each period with τ = T, as their own gates decide.  A member
    is stepped alone (collision detection on) only in periods its own gate looks in, and in
    all of them unless the long horizon's bound, the larger, cleared it (in practice it never
    does where the period's bound does not: ``tests/test_batch.py`` finds the same periods).
    """

    def __init__(self, gates: Sequence, every: int = 8):
        def column(name: str) -> np.ndarray:
            return np.array([getattr(g, name) for g in gates], dtype=float)

        self.every = every
        self._T = column("_T")
        self._rail_A = column("_rail_A")
        self._pull, self._min_gap, self._external = column("_pull"), column("_min_gap"), column("_external")
        self._down, self._travel, self._margin = column("_down"), column("_travel"), column("_margin")
        self.always = ~np.array([g.enabled for g in gates])  # an ungated member: collision detection throughout
        self._left = 0
        self._unsure = self.always  # members the long horizon could not clear (decided at the first call)

    def invalidate(self) -> None:
        """Decide afresh at the next call (a member's state was replaced)."""
        self._left = 0

    def _unsafe(self, gap_m, velocity_m_s, current_A, tau_s: np.ndarray) -> np.ndarray:
        """Which members could touch within ``tau_s`` of now (the module's bound)."""
        i_max = np.maximum(np.abs(current_A), self._rail_A)
        nearest = np.maximum(0.5 * gap_m, self._min_gap)
        travel = np.abs(velocity_m_s) * tau_s
        half_tau2 = 0.5 * tau_s * tau_s
        up = travel + half_tau2 * (self._pull * i_max * i_max / (nearest * nearest) + self._external)
        down = travel + half_tau2 * self._down
        safe = (up < 0.5 * gap_m) & (gap_m - up > self._margin) & (self._travel - gap_m - down > self._margin)
        return ~safe | self.always

    def contact_possible(
        self, gap_m: np.ndarray, velocity_m_s: np.ndarray, current_A: np.ndarray, ignored: np.ndarray | None = None
    ) -> np.ndarray:
        """Which members could touch the magnet or the post within this period; never the
        ``ignored`` (lost members, parked: a falling ball would keep the long horizon from
        clearing anyone)."""
        if self._left > 0:
            self._left -= 1
        else:
            self._unsure = self._unsafe(gap_m, velocity_m_s, current_A, self.every * self._T)
            self._left = self.every - 1
        unsure = self._unsure if ignored is None else self._unsure & ~ignored
        if not unsure.any():
            return np.zeros_like(unsure)
        return unsure & self._unsafe(gap_m, velocity_m_s, current_A, self._T)


def _views(data: mujoco.MjData) -> tuple[np.ndarray, ...]:
    """(qpos, qvel, qacc_warmstart, act, ctrl, xfrc_applied) of ``data``: what ``_copy`` (the
    first four) and ``_copy_inputs`` (the last two) move."""
    return data.qpos, data.qvel, data.qacc_warmstart, data.act, data.ctrl, data.xfrc_applied


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """A run of consecutive addresses as a slice (a view, not a gather), else the addresses."""
    if index.size and (np.diff(index) == 1).all():
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


def _constants(model: mujoco.MjModel, prefix: str) -> tuple:
    """What a member's constants are compiled into: its ball's mass, its timestep and its
    electromagnet's <config> text (``PlantParams.from_model`` reads them)."""
    instance = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_PLUGIN, prefix + PLUGIN_INSTANCE)
    start = model.plugin_attradr[instance]
    end = model.plugin_attradr[instance + 1] if instance + 1 < model.nplugin else model.npluginattr
    mass = float(model.body(prefix + BALL_BODY).mass[0])
    config = tuple(float(v) for v in bytes(model.plugin_attr[start:end]).split(b"\0") if v)
    return mass, float(model.opt.timestep), config
