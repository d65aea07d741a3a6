"""``maglev/Levitation-v0`` × N as one ``gymnasium.vector.VectorEnv``: all members in one batched step.

    envs = gymnasium.make_vec("maglev/Levitation-v0", num_envs=64, vectorization_mode="vector_entry_point")

Each member is a ``LevitationEnv`` (``maglev.gym.env``), whose plant's physics and sensors are
a column of one ``twin.batch.BatchPlant``, so a step of N members is one ``mj_step``.  The
first reset is each member's own ``LevitationEnv.reset``; after it, a member resets in place
(``_begin``): its episode drawn from its own generator by the single environment's
``draw_episode``, its plant and current loop put at the start by ``start_episode``, its first
readings from its plant's own sensors, its first observation from its own observer, its info
from ``status_info`` and ``episode_info``, all then loaded into the batch's arrays.  So a reset
costs no stepper of its own and no first look of its own (``docs/benchmarks.md``).

The step repeats ``LevitationEnv.step`` over the members, element-wise: the action mapped
as the options say, then the run loop's tick through ``sim.stepper.BatchStepper``
(``LoopStepper``'s act and observe over arrays, by ``sim.status``'s rules: the one batched
tick, ``simulate_batch``'s too); the reward is the options' own ``reward``, its ``lost`` on
the step a ball is lost.  So each member's observations, rewards, terminations and
truncations are those of a ``LevitationEnv`` given the same seed and actions
(``tests/test_batch.py`` compares them, for the default interface and ``maglev.gym.LEGACY``,
through resets in place).  The ``history`` observation is ``observation.BatchHistory``: the
members' frames in one set of arrays, and ``HistoryObserver``'s arithmetic element-wise over
them.

Autoreset: Gymnasium 1.x's ``NEXT_STEP`` mode (``SyncVectorEnv``'s): the step after a member
terminates or truncates resets it (reward 0, not terminated, not truncated, the reset's
observation and info).  Seeds: ``reset(seed=s)`` seeds member i with s + i; a list gives each
member its own.  ``reset(options={"reset_mask": mask})`` resets only the members of a boolean
mask (Gymnasium's partial reset, ``SyncVectorEnv``'s), the others going on: SB3's same-step
autoreset (``maglev.gym.sb3``) is built on it.

A batch keeps its members' plants, so members whose episodes rebuild the plant (randomised
plant constants, noise level, sensor gain or offset) step one after the other by default, and
``batched=True`` refuses them; so are members whose plant drifts (``EnvOptions.plant``'s coil
resistance drift reads the model's clock, one clock for the whole batch).

Small N: one batched step costs about a hundred NumPy calls whatever N is, more than the
physics it saves below ``BATCHED_FROM`` members (``docs/benchmarks.md``).  There, by default,
the members step one after the other, each its own ``LevitationEnv.step`` (what
``SyncVectorEnv`` does, without its wrappers and copies); the results are the same either
way (``batched=True`` or ``False`` chooses; the test runs both).
"""

from __future__ import annotations

from typing import Any, cast

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from maglev.controllers.batched.blocks import BatchDelay
from maglev.controllers.batched.current import BatchCurrentLoop
from maglev.controllers.current import CurrentLoop
from maglev.gym.env import (
    LevitationEnv,
    checked_start,
    draw_episode,
    episode_info,
    episode_reference,
    start_episode,
    status_info,
)
from maglev.gym.observation import BatchHistory, HistoryObserver
from maglev.gym.options import PLANT_FRACTIONS
from maglev.gym.reward import Reward
from maglev.sim.status import RunStatus
from maglev.sim.stepper import BatchStepper
from maglev.twin.batch import BatchPlant

_STATUSES = list(RunStatus)
_STATUS_NAMES = np.array([s.value for s in _STATUSES], dtype=object)
_OK, _DIVERGED = _STATUSES.index(RunStatus.OK), _STATUSES.index(RunStatus.DIVERGED)

#: the fewest members stepped as one batch by default (below: one after the other), the
#: crossover measured by ``python -m benchmarks.bench_batch``
BATCHED_FROM = 8


class LevitationVectorEnv(gymnasium.vector.VectorEnv):
    """N ``LevitationEnv`` stepped as one batch (module docstring).

    Parameters
    ----------
    num_envs : N, the members.
    batched : step the members as one batch (True) or one after the other (False); by
        default, as one batch from ``BATCHED_FROM`` members, unless each episode rebuilds its
        plant (randomised constants, noise level, sensor gain or offset), which a batch cannot.
    fields : ``EnvOptions`` fields, as ``gymnasium.make`` takes them (the same for every member).
    """

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, batched: bool | None = None, **fields: Any):
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs = {num_envs!r}: must be a whole number ≥ 1")
        if batched is not None and not isinstance(batched, bool):
            raise ValueError(f"batched = {batched!r}: must be True, False or None (batched from {BATCHED_FROM})")
        if render_mode is not None:
            raise ValueError(
                f"render_mode = {render_mode!r}: the batched environment does not render; use make_vec's sync mode"
            )
        fields.pop("max_episode_steps", None)  # the environment truncates its own episodes
        self.envs = [LevitationEnv(**fields) for _ in range(num_envs)]
        o = self.options = self.envs[0].options
        dr = o.randomization
        # each episode's plant is a new one: its constants, its noise level or its sensor's gain or offset drawn
        rebuilds = (
            dr.varies_plant or dr.noise_std_mm is not None or dr.sensor_gain_fraction > 0 or dr.sensor_offset_mm > 0
        )
        self.batched = num_envs >= BATCHED_FROM and not (rebuilds or o.drifts) if batched is None else batched
        if self.batched and rebuilds:
            raise ValueError(
                "LevitationVectorEnv: randomization of the plant constants, of the noise level "
                "(randomization.noise_std_mm) or of the sensor's gain or offset rebuilds each episode's plant, "
                "which a batch cannot: "
                "use batched=False or leave it unset (the members one after the other)"
            )
        if self.batched and o.drifts:
            raise ValueError(
                "LevitationVectorEnv: a coil-resistance drift (plant.coil_resistance_drift_ohm_per_s) reads the "
                "model's clock, which each episode restarts and a batch's members share: use batched=False or "
                "leave it unset (the members one after the other)"
            )
        self.num_envs = num_envs
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = {**LevitationEnv.metadata, "render_fps": o.rate_hz, "autoreset_mode": AutoresetMode.NEXT_STEP}
        self.render_mode = None
        first = self.envs[0]
        # the action's map (LevitationEnv.step's): u = c + h·a for normalised actions, then its range
        self._low, self._high = o.action_limits
        self._scale, self._range = o.action_scale, self._high - self._low
        self._normalized = o.action_units == "normalized"
        # Reward's own call takes the members' arrays; a subclass's may not
        self._reward_of_arrays = type(o.reward).__call__ is Reward.__call__
        self._centre, self._half = (self._low + self._high) / 2, (self._high - self._low) / 2
        self._history = (
            BatchHistory(first.observer, num_envs) if first.observer is not None else None
        )  # the members' history observations, in one set of arrays
        self._batch: BatchPlant | None = None
        self._stepper: BatchStepper | None = None
        n = num_envs
        self._longest_delay = o.command_delay_samples + o.max_added_delay_samples
        self._reference = np.zeros((n, o.episode_steps + 1))
        self._k = np.zeros(n, dtype=int)
        self._status = np.zeros(n, dtype=int)
        self._messages = [""] * n
        self._obs = np.zeros((n, self.single_observation_space.shape[0]), dtype=self.single_observation_space.dtype)
        self._u_prev = np.zeros(n)
        self._autoreset = np.zeros(n, dtype=bool)
        self._rows = np.arange(n)
        self._started = False

    # ---- episodes --------------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"reset(seed=…): {len(seeds)} seeds for {n} environments")
        which, options = self._reset_mask(options)
        infos: dict[str, Any] = {}
        if self.batched and self._started:
            infos = self._begin(which, seeds, options, infos)
        else:
            for i in which:
                self._obs[i], info = self.envs[i].reset(seed=seeds[i], options=options)
                infos = self._add_info(infos, info, i)
            if self.batched:
                self._build()
                self._start()
            else:
                for i in which:
                    self._track(i)
        self._autoreset[which] = False
        self._started = True
        return self._obs.copy(), infos

    def _reset_mask(self, options: dict[str, Any] | None) -> tuple[list[int], dict[str, Any] | None]:
        """Gymnasium's ``reset(options={"reset_mask": mask})``: only the members ``mask`` (a
        boolean array, one per member) reset; the others go on.  The members reset and the
        other options, which their ``LevitationEnv.reset`` takes."""
        if not options or "reset_mask" not in options:
            return list(range(self.num_envs)), options
        options = dict(options)
        mask = options.pop("reset_mask")
        if not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_envs,)):
            raise ValueError(f"reset(options=…): reset_mask must be a bool array of shape ({self.num_envs},)")
        if not self._started and not mask.all():
            raise ValueError("reset(options=…): reset_mask before the first reset must select every member")
        return np.flatnonzero(mask).tolist(), options or None

    def _build(self) -> None:
        """The batch over the members' plants, and its stepper (their plants are fixed: see the
        module docstring)."""
        plants = [env.plant for env in self.envs]
        if self._batch is None or any(a is not b for a, b in zip(plants, self._batch.members)):
            terms = self.options.model_terms  # the rung every episode's plant has (EnvOptions.plant)
            overrides = [{name: getattr(p.params, name) for name in PLANT_FRACTIONS} | terms for p in plants]
            self._batch = BatchPlant(plants, overrides)
            loops = [env.current_loop for env in self.envs]
            current = BatchCurrentLoop(cast(list[CurrentLoop], loops)) if loops[0] is not None else None
            delay = BatchDelay.of_size(self.num_envs, self._longest_delay)
            self._stepper = BatchStepper(self._batch, current, delay)

    def _start(self) -> None:
        """Every member begins the episode its environment was just reset to, where each
        environment's ``reset`` left its run (``LevitationEnv.stepper``): the first reset."""
        steppers = [env.stepper for env in self.envs]
        for i, env in enumerate(self.envs):
            self._reference[i] = env.episode_reference_m
        first = [(s.command_delay_samples, s.current_meas_A, s.status, s.message) for s in steppers]
        self._load(list(range(self.num_envs)), first)

    def _begin(
        self, which: list[int], seeds: list[int | None], options: dict[str, Any] | None, infos: dict[str, Any]
    ) -> dict[str, Any]:
        """Members ``which`` begin new episodes in place: each episode drawn from its member's
        generator by ``LevitationEnv``'s own ``draw_episode`` (reseeded where ``seeds`` says, as
        ``reset(seed=…)`` is), its plant and current loop put at its start by ``start_episode``,
        its first readings taken by the plant's own sensors and its first observation by its own
        observer, then loaded into the batch's arrays: what ``LevitationEnv.reset`` does, without
        a ``LoopStepper`` of its own.  Returns ``infos`` with the resets' added (``_add_info``)."""
        o, batch = self.options, cast(BatchPlant, self._batch)
        start = checked_start(o, options)
        first: list[tuple] = []
        items, measured = [], []
        for i in which:
            env = self.envs[i]
            if seeds[i] is not None:
                gymnasium.Env.reset(env, seed=seeds[i])  # seeds its np_random, as LevitationEnv.reset does
            episode = draw_episode(o, env.nominal_params, env.np_random, start)
            plant = batch.members[i]  # the episode's plant is this one: a batch draws no plant (__init__)
            episode_reference(o, episode.setpoint_mm, episode.initial, plant.params.travel_m, out=self._reference[i])
            start_episode(plant, env.current_loop, episode)
            # the reset's LoopStepper.observe at t_0: a state just set is finite, so it measures
            gap, velocity, current = plant.state()
            first.append((episode.command_delay_samples, plant.measure_current_A(current), None, ""))
            measured.append(plant.measure_gap_m(gap))
            items.append((i, episode, gap, velocity, current))
        self._load(which, first, measured)
        t0 = cast(BatchStepper, self._stepper).t0_s  # t_0 + 0·T: the tick of a reset
        for i, episode, gap, _, current in items:
            info = status_info(float(t0[i]), gap, current, _STATUSES[self._status[i]], self._messages[i])
            infos = self._add_info(infos, info | episode_info(episode, batch.members[i]), i)
        return infos

    def _load(self, which: list[int], first: list[tuple], measured_gap_m: list[float] | None = None) -> None:
        """Members ``which`` take up, in the batch's arrays, the episodes their plants and current
        loops were just put at the start of: ``first`` is each one's (command delay, I_m[0], the
        status and message its reset's look at t_0 gave, or None for the batch's own look),
        ``measured_gap_m`` its y[0] (None: its observation is in hand already)."""
        batch, stepper = self._batch, self._stepper
        assert batch is not None and stepper is not None
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[which] = True
        batch.load_members(mask)
        stepper.start(mask, [f[0] for f in first])
        # the reset's own look at t_0 (its LoopStepper.observe): the status rules go on from there
        ref0, state = self._reference[:, 0], (batch.gap_m, batch.velocity_m_s, batch.current_A)
        found = dict(stepper.monitor.check(stepper.time_s, ref0, *state, mask))
        for i, (_, current_meas, status, message) in zip(which, first):
            self._k[i] = 0
            stepper.current_meas_A[i] = current_meas
            if status is None:
                status, message = found.get(i, (RunStatus.OK, ""))
            self._status[i], self._messages[i] = _STATUSES.index(status), message
            if status is not RunStatus.OK:
                stepper.lose(i, (status, message))
            self._u_prev[i] = stepper.held_command[i]
        if stepper.current_loop is not None:
            stepper.current_loop.load(which, [self.envs[i].current_loop for i in which])
        if self._history is not None:
            for j, i in enumerate(which):
                observer = cast(HistoryObserver, self.envs[i].observer)
                if measured_gap_m is not None:  # the reset's observer at its first readings, and its observation
                    held, delay = float(stepper.held_command[i]), int(stepper.delay.n[i])
                    observer.reset(measured_gap_m[j], float(stepper.current_meas_A[i]), held, delay)
                    self._obs[i] = observer.observe(self._reference[i], 0, float(batch.velocity_m_s[i]))
                self._history.load(i, observer)
        elif measured_gap_m is not None:  # legacy: (y_0, I_m,0, r_0, the held command)
            for j, i in enumerate(which):
                self._obs[i] = (measured_gap_m[j], stepper.current_meas_A[i], ref0[i], stepper.held_command[i])

    # ---- stepping --------------------------------------------------------------------------
    def step(self, actions):
        if not self._started:
            raise RuntimeError("LevitationVectorEnv.step() before reset()")
        o, n = self.options, self.num_envs
        resetting = self._autoreset.copy()
        stepping = ~resetting
        if (stepping & (self._k >= o.episode_steps)).any():
            raise RuntimeError("LevitationVectorEnv.step(): a member's episode was truncated; reset()")
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape not in ((n, 1), (n,)):  # one number a member, as action_space is
            raise ValueError(
                f"LevitationVectorEnv.step(): actions of shape {actions.shape}; action_space is "
                f"{self.action_space} (one number for each of the {n} members)"
            )
        if not self.batched:
            return self._step_each(actions.reshape(n, 1), resetting)
        batch, stepper = self._batch, self._stepper
        assert batch is not None and stepper is not None
        stepper.stop(resetting)  # their episodes ended at the last step: reset below
        command = actions.reshape(n)
        if self._normalized:
            command = self._centre + self._half * command
        stepper.act(command)  # LoopStepper.act: delay, current loop, the command check, the physics
        stepped = stepper.stepped
        u = np.minimum(np.maximum(command, self._low), self._high)
        # LoopStepper.observe at the new tick, by sim.status's rules (the stepped members only)
        self._k = stepper.k.copy()
        ref = self._reference[self._rows, np.minimum(self._k, o.episode_steps)]
        y, current_meas = stepper.observe(ref)
        gap, velocity, current, t = stepper.gap_m, stepper.velocity_m_s, stepper.current_A, stepper.time_s
        for i in np.flatnonzero(stepping & ~stepper.running).tolist():
            end = stepper.end[i]
            if end is not None:
                self._end(i, end)
        ok = stepped & (self._status == _OK)
        # the reward: the options' own for a held ball, o.reward.lost on the step it is lost
        reward = np.where(stepping, o.reward.lost, 0.0)
        if ok.any():
            rows = np.flatnonzero(ok)
            error, fraction, rate = (ref - gap)[rows], (u / self._scale)[rows], ((u - self._u_prev) / self._range)[rows]
            if self._reward_of_arrays:  # one call for the members
                reward[rows] = o.reward(error, fraction, rate)
            else:  # a user's Reward subclass: called as one environment calls it, a member at a time
                reward[rows] = list(map(o.reward, error.tolist(), fraction.tolist(), rate.tolist()))
        update = stepped & (self._status != _DIVERGED)
        self._u_prev = np.where(update, u, self._u_prev)
        if self._history:
            self._observe_history(update, stepping, y, current_meas, u, velocity)
        elif update.all():
            obs = self._obs
            obs[:, 0], obs[:, 1], obs[:, 2], obs[:, 3] = y, current_meas, ref, u
        else:
            self._obs[update] = np.stack([y, current_meas, ref, u], axis=1)[update]
        terminated = stepping & (self._status != _OK)
        truncated = stepping & ~terminated & (self._k >= o.episode_steps)
        infos: dict[str, Any] = self._infos(t, gap, current, stepping)
        if resetting.any():
            infos = self._begin(np.flatnonzero(resetting).tolist(), [None] * n, None, infos)
        self._autoreset = terminated | truncated
        return self._obs.copy(), reward, terminated, truncated, infos

    def _step_each(self, actions: np.ndarray, resetting: np.ndarray):
        """``step`` with the members one after the other: each its own ``LevitationEnv.step``
        (or, after its episode ended, ``reset``), the results gathered as the batch's are."""
        n = self.num_envs
        obs, reward = self._obs, np.zeros(n)
        terminated, truncated = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        t, gap, current = np.zeros(n), np.zeros(n), np.zeros(n)
        resets = []
        for i, env in enumerate(self.envs):
            if resetting[i]:
                obs[i], info = env.reset()
                resets.append((i, info))
            else:
                obs[i], reward[i], terminated[i], truncated[i], info = env.step(actions[i])
                t[i], gap[i], current[i] = info["time_s"], info["gap_m"], info["current_A"]
            self._track(i)
        infos: dict[str, Any] = self._infos(t, gap, current, ~resetting)
        for i, info in resets:
            infos = self._add_info(infos, info, i)
        self._autoreset = terminated | truncated
        return obs.copy(), reward, terminated, truncated, infos

    def _track(self, i: int) -> None:
        """Member i's step count and status, read from its environment (stepped by itself)."""
        stepper = self.envs[i].stepper
        self._k[i], self._status[i], self._messages[i] = stepper.k, _STATUSES.index(stepper.status), stepper.message

    def _observe_history(self, update, stepping, y, current_meas, u, velocity) -> None:
        """The members' history observations (``BatchHistory``: each member's own observer's
        arithmetic, element-wise): readings pushed where they stand, then observed at k."""
        history = cast(BatchHistory, self._history)
        history.push(np.flatnonzero(update), y, current_meas, u)
        rows = np.flatnonzero(stepping)
        if rows.size:
            k = np.minimum(self._k[rows], self.options.episode_steps)
            self._obs[rows] = history.observe(rows, self._reference, k, velocity)

    def _end(self, i: int, loss) -> None:
        status, message = loss
        self._status[i] = _STATUSES.index(status)
        self._messages[i] = message

    def _infos(self, t, gap, current, stepping) -> dict[str, Any]:
        """``LevitationEnv``'s step info over the members that stepped (arrays with ``_key`` masks)."""
        status = _STATUS_NAMES[self._status]
        out: dict[str, Any] = {"time_s": t, "gap_m": gap, "current_A": current, "status": status}
        for key in ("time_s", "gap_m", "current_A", "status"):
            out["_" + key] = stepping
        lost = stepping & (self._status != _OK)
        if lost.any():
            out["message"] = np.array(self._messages, dtype=object)
            out["_message"] = lost
        return out

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
