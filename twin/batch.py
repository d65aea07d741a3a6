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
    y_i = T_b,i − K_r,i·ADC_i((u_i + c_i·u_i²)/K_s,i + n_i),   I_m,i = ADC_i(R_s,i·I_i)/R_s,i

with u_i = T_b,i − x_b,i − x_o,i, c_i the sensor's quadratic term (0: linear) and n_i member
i's own seeded noise stream, drawn in the same blocks as ``PositionSensor``'s.

Contacts: the batch model never detects collisions.  Each member keeps its contact gate
(``twin.contact``): in a period where a member *could* touch the magnet or the post, that
member alone is stepped in its own one-ball model with collision detection on, from the same
state (time, q, q̇, activation, warm start, control, applied force), and its state is copied
back.  A member alone in consecutive periods already holds that state in its own data, so
only its control and force are copied in.  So a ball resting on its post costs only its own
contacts, and its trajectory is the single plant's, bit for bit.

A state MuJoCo cannot integrate (``twin.plant.state_reset``) resets the whole batch's
``mjData``.  The batch keeps the state each period starts from (``mj_getState``), so it puts
that state back, parks the member MuJoCo named (``park``), and steps the period again: that
member is lost, as its single run is (``resets`` names it, with MuJoCo's warning), and the
others' period is the one they would have had.  A member stepped alone may be reset in its
own data: it is lost and parked too.  ``capture_warnings()`` counts MuJoCo's warnings per
member (``member_warnings``), each in the words its own single run would have heard.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence

import mujoco
import numpy as np

from maglev.twin.contact import CONTACT_BIT, BatchContactGate
from maglev.twin.model import MODEL_PATH, model_spec
from maglev.twin.params import BALL_BODY, COIL_ACTUATOR, GAP_JOINT, PLUGIN_INSTANCE
from maglev.twin.plant import STATE_RESET_WARNINGS, Plant, reset_text, state_reset
from maglev.twin.sensor import BatchSensors
from maglev.twin.warnings import CapturedWarnings, captured_warnings

#: what ``mj_getState`` keeps of a period's start: everything ``mj_step`` integrates from
_STATE = int(mujoco.mjtState.mjSTATE_INTEGRATION)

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
        # every activation of each member's coil: its current, and the eddy lag's state where it has one
        self._activations = [_activations(m, int(u)) for u in self.actuator_index]
        self._member_activations = [_activations(p.model, p.actuator_index) for p in self.members]
        # the arrays _copy moves state between (a view of an MjData field is made on each attribute read)
        self._batch_views = _views(self.data)
        self._member_views = [_views(p.data) for p in self.members]
        #: members whose own data holds their state in the batch (stepped alone last period)
        self._in_step = np.zeros(n, dtype=bool)
        self._dof_member = {int(a): i for i, a in enumerate(self.velocity_index.tolist())}
        self._qpos_member = {int(a): i for i, a in enumerate(self.gap_index.tolist())}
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
        self.sensors = BatchSensors([p.position_sensor for p in self.members], [p.current_sensor for p in self.members])
        self.gate = BatchContactGate([p.contact_gate for p in self.members])
        self.parked = np.zeros(n, dtype=bool)
        #: the members MuJoCo reset in the last period: (member, (warning, its own index))
        self.resets: list[tuple[int, tuple[int, int]]] = []
        #: each member's MuJoCo warnings, while ``capture_warnings()`` is entered
        self.member_warnings = [CapturedWarnings() for _ in range(n)]
        self._pending: CapturedWarnings | None = None
        self._saved = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        self.load_members()

    # ---- state -----------------------------------------------------------------------------
    def load_members(self, which: np.ndarray | None = None) -> None:
        """Copy the members' own state (``which`` of them, default all) into the batch."""
        for i in range(self.n) if which is None else np.flatnonzero(which).tolist():
            self._copy(i, to_member=False)
            self._copy_inputs(i, to_member=False)
            self._in_step[i] = False
            state_reset(self.members[i].data)  # its counters cleared: a reset when it steps alone is seen
        if which is None:
            self.data.time = self.members[0].data.time
            self.parked[:] = False
        else:
            self.parked &= ~which
        self.sensors.adopt(None if which is None else np.flatnonzero(which))
        self.gate.invalidate(which)
        if which is None:  # a reset member's derived quantities: mj_step computes them from its state
            mujoco.mj_forward(self.model, self.data)

    def _copy(self, i: int, to_member: bool) -> None:
        """The state of member i between its own data and the batch's: q, q̇, warm start and
        activation (with ``_copy_inputs`` and the time, ``mjSTATE_INTEGRATION``'s fields this
        model uses)."""
        q, v, _, _, _ = self._addresses[i]
        mq, mv, _, _, _ = self._member_addresses[i]
        a, ma = self._activations[i], self._member_activations[i]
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
        """x_b of every member [m] (a copy: the batch's own addresses may be a slice, a view)."""
        return self.data.qpos[self.gap_index].copy()

    @property
    def velocity_m_s(self) -> np.ndarray:
        """dx_b/dt of every member [m/s] (a copy)."""
        return self.data.qvel[self.velocity_index].copy()

    @property
    def current_A(self) -> np.ndarray:
        """I of every member [A] (a copy)."""
        return self.data.act[self.current_index].copy()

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
        self.resets = []
        mujoco.mj_getState(self.model, data, self._saved, _STATE)
        mujoco.mj_step(self.model, data, self.nstep)
        reset = state_reset(data)
        while reset is not None:  # the period again, from its start, without the member MuJoCo named
            i, local = self._member_of(reset)
            mujoco.mj_setState(self.model, data, self._saved, _STATE)
            if i in alone:  # its own model decides (below); its copy here only sits the period out
                self._sit_out(i)
                self._drop_pending()
            else:
                self._attribute(i, reset, local)
                self.resets.append((i, (reset[0], local)))
                self.park(_mask(self.n, i))
            mujoco.mj_getState(self.model, data, self._saved, _STATE)  # the period's start, without it
            mujoco.mj_step(self.model, data, self.nstep)
            reset = state_reset(data)
        self._give_pending(None)
        self._in_step[:] = False
        for i in alone:
            member = self.members[i]
            member.model.opt.disableflags &= ~CONTACT_BIT
            mujoco.mj_step(member.model, member.data, self.nstep)
            self._give_pending(i)
            own = state_reset(member.data)
            if own is not None:
                self.resets.append((i, own))
                self.park(_mask(self.n, i))
                continue
            self._copy(i, to_member=False)
            self._in_step[i] = True
        return voltage

    def _member_of(self, reset: tuple[int, int]) -> tuple[int, int]:
        """(member, its own index) of a batch reset's DOF (or, for a bad position, coordinate)."""
        kind, index = reset
        owners = self._qpos_member if kind == STATE_RESET_WARNINGS[0] else self._dof_member
        first = max(a for a in owners if a <= index)
        return owners[first], index - first

    def _sit_out(self, i: int) -> None:
        """Member i's copy in the batch at rest on its post, coil off, no force, for this period
        (a member stepped alone: its own data holds its state, copied back after the period)."""
        q, v, a, u, b = self._addresses[i]
        bq, bv, _, ba, bu, bf = self._batch_views
        bq[q], bv[v], ba[a], bu[u], bf[b] = self.travel_m[i], 0.0, 0.0, 0.0, 0.0

    # ---- MuJoCo's warnings, per member -----------------------------------------------------
    @contextlib.contextmanager
    def capture_warnings(self) -> Iterator[list[CapturedWarnings]]:
        """Within the block, each MuJoCo warning counted for the member whose step raised it
        (``member_warnings``, fresh at entry); none reaches ``MUJOCO_LOG.TXT``."""
        self.member_warnings = [CapturedWarnings() for _ in range(self.n)]
        with captured_warnings(keep_texts=True) as pending:
            self._pending = pending
            try:
                yield self.member_warnings
            finally:
                self._pending = None

    def _attribute(self, i: int, reset: tuple[int, int], local: int) -> None:
        """The batch's warning of a reset, in member i's words (its own DOF), to member i."""
        if self._pending is None:
            return
        batch_text, own_text = reset_text(reset[0], reset[1]), reset_text(reset[0], local)
        for text in self._pending.take():
            self.member_warnings[i].record(own_text + text[len(batch_text) :] if text.startswith(batch_text) else text)

    def _drop_pending(self) -> None:
        """The warnings since the last look were nobody's (a copy that sat the period out)."""
        if self._pending is not None:
            self._pending.take()

    def _give_pending(self, i: int | None) -> None:
        """The warnings raised since the last look, to member i (None: to every member, as a
        warning of the batch's model would have come in each single run)."""
        if self._pending is None:
            return
        for text in self._pending.take():
            for member in range(self.n) if i is None else (i,):
                self.member_warnings[member].record(text)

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


def _mask(n: int, i: int) -> np.ndarray:
    mask = np.zeros(n, dtype=bool)
    mask[i] = True
    return mask


def _views(data: mujoco.MjData) -> tuple[np.ndarray, ...]:
    """(qpos, qvel, qacc_warmstart, act, ctrl, xfrc_applied) of ``data``: what ``_copy`` (the
    first four) and ``_copy_inputs`` (the last two) move."""
    return data.qpos, data.qvel, data.qacc_warmstart, data.act, data.ctrl, data.xfrc_applied


def _activations(model: mujoco.MjModel, actuator: int) -> slice:
    """The addresses of an actuator's activations in mjData.act."""
    first = int(model.actuator_actadr[actuator])
    return slice(first, first + int(model.actuator_actnum[actuator]))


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
