"""The batch (twin/batch.py, controllers/batched/, sim/batch.py, maglev/gym/vector.py,
maglev/sweep/batch.py): each member is its single run, bit for bit."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from maglev.sim.batch import simulate_batch
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.runner import prepare, run
from maglev.sim.status import RunStatus
from maglev.twin.batch import batch_model, member_prefix
from maglev.twin.model import load_model
from maglev.twin.params import BALL_BODY
from maglev.twin.plant import PlantStatus

BASE = RunConfig(duration_s=1.5)


def assert_same_run(single, batched) -> None:
    """The batched member's trace and outcome are the single run's, bit for bit."""
    assert single.outcome == batched.outcome
    assert list(single.trace.columns) == list(batched.trace.columns)
    for name, column in single.trace.columns.items():
        np.testing.assert_array_equal(batched.trace[name], column, err_msg=name)


def test_members_are_apart_and_keep_their_constants():
    overrides = [{}, {"mass_kg": 0.08, "km": 7e-5}, {"inductance_H": 0.5, "coil_resistance_ohm": 12.0}]
    model = batch_model(overrides)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    # every collidable geom of one member is farther from every geom of another than their bounding spheres
    owner = np.array([int(model.geom(g).name.split("/")[0][1:]) for g in range(model.ngeom)])
    for a in range(model.ngeom):
        for b in range(a + 1, model.ngeom):
            if owner[a] != owner[b]:
                gap = np.linalg.norm(data.geom_xpos[a] - data.geom_xpos[b])
                assert gap > model.geom_rbound[a] + model.geom_rbound[b]
    nominal = float(load_model().body(BALL_BODY).mass[0])
    for i, member in enumerate(overrides):
        assert model.body(member_prefix(i) + BALL_BODY).mass[0] == member.get("mass_kg", nominal)


def test_batched_eimc_runs_are_their_single_runs():
    configs = [
        BASE.with_overrides({"seed": 1}),
        BASE.with_overrides({"seed": 2, "mass_kg": 0.075, "delay_ms": 2.0}),
        BASE.with_overrides({"seed": 3, "km": 7e-5, "controller.lambda_s": 0.3, "sensor_offset_mm": 0.1}),
        BASE.with_overrides(
            {
                "seed": 4,
                "initial": "levitating",
                "reference": "setpoint",
                "disturbance": "force",
                "disturbance_start_s": 0.5,
                "disturbance_end_s": 0.8,
            }
        ),
        BASE.with_overrides({"seed": 5, "ideal_sensor": True, "disturbance": "output", "disturbance_start_s": 0.3}),
        BASE.with_overrides({"seed": 6, "contact_gating": False, "noise_std_mm": 0.0}),
    ]
    for single, batched in zip([run(c, progress=False) for c in configs], simulate_batch(configs)):
        assert single.outcome.status is RunStatus.OK
        assert_same_run(single, batched)


@pytest.mark.parametrize("controller", ["piv", "lqr", "imc"])
def test_each_builtin_controller_batched_is_its_single_run(controller):
    configs = [
        BASE.with_overrides({"controller": controller, "seed": 7}),
        BASE.with_overrides({"controller": controller, "seed": 8, "mass_kg": 0.072, "disturbance": "input"}),
    ]
    for single, batched in zip([run(c, progress=False) for c in configs], simulate_batch(configs)):
        assert_same_run(single, batched)


def test_a_member_is_stepped_alone_exactly_when_its_own_gate_would_look_for_contacts(monkeypatch):
    """The batch's gate (a long horizon, then a period's) against each single run's ContactGate:
    the same periods with collision detection on, for a lift-off from the post, a square wave
    that swings near the magnet, and a lost ball (frozen: never alone after its loss)."""
    from maglev.twin import batch, contact

    configs = [
        BASE.with_overrides({"seed": 1}),
        BASE.with_overrides({"seed": 2, "reference": "square", "setpoint_mm": 6.0, "square_amplitude_mm": 2.5}),
        BASE.with_overrides({"seed": 3, "controller": "imc"}),  # strikes the magnet
    ]
    looked: list[list[int]] = [[] for _ in configs]
    tick = [0]
    update = contact.ContactGate.update

    def recorded_update(gate, *state):
        update(gate, *state)
        if not gate.off:
            looked[member[0]].append(tick[0])
        tick[0] += 1

    monkeypatch.setattr(contact.ContactGate, "update", recorded_update)
    member = [0]
    singles = []
    for i, config in enumerate(configs):
        member[0], tick[0] = i, 0
        singles.append(run(config, progress=False))
    monkeypatch.setattr(contact.ContactGate, "update", update)
    assert singles[2].outcome.status == PlantStatus.HIT_MAGNET
    assert all(looked)  # every run starts on the post: detection is on there

    alone: list[list[int]] = [[] for _ in configs]
    step = batch.BatchPlant.step

    def recorded_step(plant, voltage, active=None, state=None):
        possible = plant.gate.contact_possible
        decided = []

        def spy(*args):
            decided.append(possible(*args))
            return decided[-1]

        plant.gate.contact_possible = spy
        try:
            return step(plant, voltage, active, state)
        finally:
            del plant.gate.contact_possible
            k = tick[0]
            tick[0] += 1
            for i in np.flatnonzero(decided[0] & (True if active is None else active)).tolist():
                alone[i].append(k)

    tick[0] = 0
    monkeypatch.setattr(batch.BatchPlant, "step", recorded_step)
    for single, batched in zip(singles, simulate_batch(configs)):
        assert_same_run(single, batched)
    assert alone == looked


@pytest.mark.parametrize(
    "controller, vectorised", [("eimc", "BatchEIMC"), ("piv", "BatchPIV"), ("imc", "BatchIMC"), ("lqr", "BatchLQR")]
)
def test_each_builtin_controller_batches_as_its_vectorised_law(controller, vectorised):
    """Not one object per member: the LQR's batch checks its sums against the scalar law's BLAS
    on contiguous vectors, as the law computes them (a strided column takes another kernel, which
    had sent every LQR batch to one object per member).  Its default chain (no delay, order 4)
    is summed left to right by numpy's bundled OpenBLAS."""
    from threadpoolctl import threadpool_info

    from maglev.sim.members import batch_controller

    if controller == "lqr" and not any(pool.get("internal_api") == "openblas" for pool in threadpool_info()):
        pytest.skip("the LQR batches where the BLAS sums as checked: numpy's bundled OpenBLAS does")
    runs = [prepare(BASE.with_overrides({"controller": controller, "seed": s})) for s in (1, 2, 3)]
    batch = batch_controller([r.controller for r in runs], [1.0] * len(runs))
    assert type(batch).__name__ == vectorised


class Wrapped:
    """A user's controller: only dt, reset() and step(); it raises after ``fail_at_s``."""

    def __init__(self, inner, fail_at_s: float = np.inf):
        self.inner, self.dt, self.fail_at_s = inner, inner.dt, fail_at_s

    def reset(self, initial_gap_m=None):
        self.inner.reset(initial_gap_m)

    def step(self, t_s, ref_m, gap_meas_m):
        if t_s >= self.fail_at_s:
            raise RuntimeError("the user's bug")
        return self.inner.step(t_s, ref_m, gap_meas_m)


@pytest.mark.parametrize("controller", ["eimc", "mpc"])  # stepped as a batch; measuring: each its own run
def test_a_batchs_member_counts_the_warnings_its_preparation_raised_as_its_single_run(monkeypatch, controller):
    """A config's MuJoCo warnings while it is prepared are its own (``sim.runner.run`` counts
    them): the batch counts them too, on both of its paths."""
    import maglev.sim.batch as batch
    import maglev.sim.runner as runner

    def warns(config):
        mujoco.get_mju_user_warning()("raised while preparing")  # the handler captured_warnings installed
        return prepare(config)

    monkeypatch.setattr(batch, "prepare", warns)
    monkeypatch.setattr(runner, "prepare", warns)
    configs = [RunConfig(controller=controller, duration_s=0.05, seed=k) for k in range(2)]
    singles, members = [run(c) for c in configs], simulate_batch(configs)
    for single, member in zip(singles, members):
        assert single.mujoco_warnings >= 1 and single.mujoco_warning == "raised while preparing"
        assert (member.mujoco_warnings, member.mujoco_warning) == (single.mujoco_warnings, single.mujoco_warning)


def test_a_lost_member_is_frozen_and_the_others_go_on():
    """IMC strikes the magnet (the paper's point), a user's controller raises, a mix of types
    runs one object per member: each is its single run, with its own status and time."""
    configs = [
        BASE.with_overrides({"controller": "imc", "seed": 1}),
        BASE.with_overrides({"seed": 2}),
        BASE.with_overrides({"controller": "piv", "seed": 3}),
    ]

    def prepared():
        runs = [prepare(c) for c in configs]
        runs[1] = dataclasses.replace(runs[1], controller=Wrapped(runs[1].controller, fail_at_s=0.7))
        runs[2] = dataclasses.replace(runs[2], controller=Wrapped(runs[2].controller))
        return runs

    singles = [run(p, progress=False) for p in prepared()]
    batched = simulate_batch(prepared())
    assert [r.outcome.status for r in singles] == [
        PlantStatus.HIT_MAGNET,
        RunStatus.CONTROLLER_ERROR,
        RunStatus.OK,
    ]
    for single, member in zip(singles, batched):
        assert member.outcome.status is single.outcome.status
        assert member.outcome.t_end_s == single.outcome.t_end_s
        assert member.outcome.message == single.outcome.message
        for name, column in single.trace.columns.items():
            np.testing.assert_array_equal(member.trace[name], column, err_msg=name)
    assert batched[0].outcome.t_end_s < 1.0 and len(batched[2].trace) == BASE.samples


@pytest.mark.parametrize(
    "other, words",
    [
        ({"rate_hz": 500.0}, "rate_hz"),
        ({"duration_s": 2.0}, "duration"),
        ({"fault_spike_mm": 0.5}, "fault"),
    ],
)
def test_a_batch_refuses_runs_it_cannot_step_together(other, words):
    with pytest.raises(ConfigError, match=words):
        simulate_batch([BASE, BASE.with_overrides(other)])


def _users_reward():
    """A user's ``Reward`` subclass whose call only floats can take (an ``if`` on the error): the
    batch calls it a member at a time, as one environment does."""
    from maglev.gym.reward import Reward

    class Banded(Reward):
        def __call__(self, error_m, action_fraction, rate_fraction=0.0):
            return 1.0 - action_fraction * action_fraction if abs(error_m) < 1e-3 else 0.0

    return Banded()


VECTOR_INTERFACES = {
    # (options, the action that holds about 1.5 A, the band of the pushes)
    "legacy": ({"observation": "legacy", "reward": "legacy", "action_units": "physical"}, 1.5, (0.3, 2.7)),
    "default": ({}, 0.0, (-0.8, 0.8)),
    # a delay line (and a delay drawn per episode), the reference's preview and the true velocity
    "default, delayed, previewed, privileged": (
        {
            "command_delay_ms": 2.0,
            "randomization": {"max_added_delay_ms": 3.0},
            "observation": {"preview_samples": 3, "privileged": True},
        },
        0.0,
        (-0.8, 0.8),
    ),
    "default at 250 Hz, perturbed starts": (
        {"rate_hz": 250.0, "initial_offset_mm": 1.0, "initial_velocity_mm_s": 20.0},
        0.0,
        (-0.8, 0.8),
    ),
    # a rung of the plant's ladder (EnvOptions.plant): the force law's offset and K_m's
    # saturation in every member's plugin, the sensor's quadratic term in the batch's sensor chain
    "a rung of the ladder": (
        {"plant": {"force_gap_offset_mm": 0.3, "km_saturation_per_A2": 0.03, "sensor_quadratic_per_mm": 0.004}},
        0.0,
        (-0.8, 0.8),
    ),
    "a user's reward": ({"reward": _users_reward()}, 0.0, (-0.8, 0.8)),
    # short episodes from the post: every reset puts a ball back on its post (contact periods)
    "legacy, from the post": (
        {"observation": "legacy", "reward": "legacy", "action_units": "physical", "initial": "post", "episode_s": 0.4},
        1.4,
        (0.0, 3.0),
    ),
}


@pytest.mark.parametrize("batched", [True, False], ids=["batched", "one after the other"])
@pytest.mark.parametrize("interface", list(VECTOR_INTERFACES))
def test_the_vector_env_is_n_single_envs(interface, batched):
    gymnasium = pytest.importorskip("gymnasium")
    import maglev.gym  # noqa: F401  registers the ids
    from maglev.gym.env import LevitationEnv

    n = 3
    fields, hold_action, (push_low, push_high) = VECTOR_INTERFACES[interface]
    vector = gymnasium.make_vec(
        "maglev/Levitation-v0", num_envs=n, vectorization_mode="vector_entry_point", batched=batched, **fields
    )
    assert isinstance(vector, gymnasium.vector.VectorEnv) and vector.unwrapped.batched is batched
    singles = [LevitationEnv(**fields) for _ in range(n)]
    assert vector.single_observation_space == singles[0].observation_space
    obs, _ = vector.reset(seed=10)
    np.testing.assert_array_equal(obs, [env.reset(seed=10 + i)[0] for i, env in enumerate(singles)])
    rng = np.random.default_rng(0)
    autoreset = [False] * n
    ends = 0
    for step in range(2600):
        # hold, then push hard enough to lose the ball now and then: terminations and resets
        hold = np.full((n, 1), hold_action) + 0.02 * rng.normal(size=(n, 1))
        actions = rng.uniform(push_low, push_high, (n, 1)) if step % 600 > 350 else hold
        obs, rewards, terminated, truncated, infos = vector.step(actions)
        for i, env in enumerate(singles):
            if autoreset[i]:
                first, info = env.reset()
                expected = (first, 0.0, False, False, info)
            else:
                expected = env.step(actions[i])
            autoreset[i] = expected[2] or expected[3]
            np.testing.assert_array_equal(obs[i], expected[0])
            assert (rewards[i], terminated[i], truncated[i]) == expected[1:4]
            # the info: the step's (or the reset's) keys, each where its mask says
            info = {
                k: v[i]
                for k, v in infos.items()
                if not (k.startswith("_") or isinstance(v, dict)) and infos["_" + k][i]
            }
            assert info.keys() >= {"time_s", "gap_m", "current_A", "status"}
            for key in ("time_s", "gap_m", "current_A", "status", "message", "setpoint_m", "sensor_seed"):
                assert info.get(key) == expected[4].get(key), key
        ends += int(terminated.sum() + truncated.sum())
    assert ends >= n  # every member ended an episode (and was reset) at least once
    vector.close()


@pytest.mark.parametrize("interface", ["default", "legacy, from the post"])
def test_a_batched_reset_in_place_is_the_single_envs_reset(interface):
    """A batch's members reset in place (``LevitationVectorEnv._begin``: the episode drawn by
    ``draw_episode``, loaded into the arrays): a partial reset with seeds and options, and a
    second full reset, give each member its single environment's observation and info, and
    the episodes go on as the single environments' do; an option a single environment refuses
    is refused alike."""
    gymnasium = pytest.importorskip("gymnasium")
    import maglev.gym  # noqa: F401  registers the ids
    from maglev.gym.env import LevitationEnv

    n = 3
    fields, hold_action, _ = VECTOR_INTERFACES[interface]
    vector = gymnasium.make_vec(
        "maglev/Levitation-v0", num_envs=n, vectorization_mode="vector_entry_point", batched=True, **fields
    )
    singles = [LevitationEnv(**fields) for _ in range(n)]
    vector.reset(seed=3)
    for i, env in enumerate(singles):
        env.reset(seed=3 + i)
    hold = np.full((n, 1), hold_action)

    def step_all(steps):
        for _ in range(steps):
            obs, rewards, terminated, truncated, _ = vector.step(hold)
            for i, env in enumerate(singles):
                expected = env.step(hold[i])
                np.testing.assert_array_equal(obs[i], expected[0])
                assert (rewards[i], terminated[i], truncated[i]) == expected[1:4]

    def compare(obs, infos, expected, members):
        for i in members:
            np.testing.assert_array_equal(obs[i], expected[i][0])
            for key in ("time_s", "gap_m", "setpoint_m", "initial", "initial_gap_m", "sensor_seed", "status"):
                assert infos["_" + key][i] and infos[key][i] == expected[i][1][key], key
            assert infos["plant"]["km"][i] == expected[i][1]["plant"]["km"]
        assert not any(infos["_setpoint_m"][i] for i in range(n) if i not in members)

    step_all(30)
    options = {"setpoint_mm": 9.5, "initial": "post"}
    mask = np.array([True, False, True])
    obs, infos = vector.reset(seed=[11, None, None], options={"reset_mask": mask} | options)
    expected = {0: singles[0].reset(seed=11, options=options), 2: singles[2].reset(options=options)}
    compare(obs, infos, expected, [0, 2])
    step_all(40)
    obs, infos = vector.reset(seed=20, options={"initial_gap_mm": 8.0})
    expected = {i: env.reset(seed=20 + i, options={"initial_gap_mm": 8.0}) for i, env in enumerate(singles)}
    compare(obs, infos, expected, [0, 1, 2])
    step_all(40)
    with pytest.raises(ValueError, match="initial_gap_mm"):
        singles[0].reset(options={"initial_gap_mm": -1.0})
    with pytest.raises(ValueError, match="initial_gap_mm"):
        vector.reset(options={"initial_gap_mm": -1.0})
    vector.close()


def test_the_vector_env_one_after_the_other_runs_randomised_plants_a_batch_refuses():
    """Plant constants drawn per episode rebuild a member's plant: refused in a batch (naming
    the way out), stepped one after the other by default and when asked, each member its
    single environment."""
    gymnasium = pytest.importorskip("gymnasium")
    import maglev.gym  # noqa: F401  registers the ids
    from maglev.gym.env import LevitationEnv

    fields = {"randomization": "declared"}
    for refused in (fields, {"randomization": {"sensor_offset_mm": 0.1}}):  # a sensor drawn: a new plant too
        with pytest.raises(ValueError, match="batched=False"):
            gymnasium.make_vec(
                "maglev/Levitation-v0", num_envs=2, vectorization_mode="vector_entry_point", batched=True, **refused
            )
    many = gymnasium.make_vec("maglev/Levitation-v0", num_envs=8, vectorization_mode="vector_entry_point", **fields)
    assert many.unwrapped.batched is False  # the default where a batch cannot be
    vector = gymnasium.make_vec(
        "maglev/Levitation-v0", num_envs=2, vectorization_mode="vector_entry_point", batched=False, **fields
    )
    singles = [LevitationEnv(**fields) for _ in range(2)]
    obs, infos = vector.reset(seed=4)
    assert infos["plant"]["mass_kg"][0] != infos["plant"]["mass_kg"][1]  # each member its own draw
    np.testing.assert_array_equal(obs, [env.reset(seed=4 + i)[0] for i, env in enumerate(singles)])
    autoreset, ends = [False, False], 0
    for _ in range(300):
        obs, rewards, terminated, truncated, _ = vector.step(np.zeros((2, 1)))
        for i, env in enumerate(singles):
            expected = (env.reset()[0], 0.0, False, False) if autoreset[i] else env.step(np.zeros(1))[:4]
            autoreset[i] = expected[2] or expected[3]
            np.testing.assert_array_equal(obs[i], expected[0])
            assert (rewards[i], terminated[i], truncated[i]) == expected[1:4]
        ends += int(terminated.sum())
    assert ends >= 2  # a constant mid-range command loses the ball: episodes ended and were redrawn


def test_sweep_points_batched_give_run_points_rows():
    from maglev.sweep import run_point, run_points

    base = {"duration_s": 1.0}
    items = [
        (0, {"mass_kg": 0.07}),
        (3, {"controller.lambda_s": 0.3}),
        (4, {"controller": "piv"}),
        (5, {"mass_kg": -1}),
    ]
    expected = [run_point("servo", base, point, index, 7) for index, point in items]
    got = run_points("servo", base, items, 7)
    assert len(got) == len(expected)
    for rows, want in zip(got, expected):
        assert len(rows) == len(want)
        for row, wanted in zip(rows, want):
            ignore = {"wall_time_s", "traceback"}
            assert {k: v for k, v in row.items() if k not in ignore} == {
                k: v for k, v in wanted.items() if k not in ignore
            }
    assert got[-1][0]["status"] == "error"


def test_a_sweep_batches_only_the_groups_of_at_least_min_batch_runs(monkeypatch):
    """Three EIMC points and two PIV points with ``min_batch=3``: the EIMC runs step as one
    batch, the PIV runs alone (a group below the crossover), and the rows are run_point's."""
    from maglev.sweep import batch as sweep_batch
    from maglev.sweep import run_point, run_points

    sizes: list[int] = []
    simulate = sweep_batch.simulate_batch

    def spy(prepared):
        sizes.append(len(prepared))
        return simulate(prepared)

    monkeypatch.setattr(sweep_batch, "simulate_batch", spy)
    base = {"duration_s": 0.5}
    items = [(i, {"seed": i} | ({"controller": "piv"} if i >= 3 else {})) for i in range(5)]
    got = run_points("servo", base, items, 7, min_batch=3)
    assert sizes == [3]
    ignore = {"wall_time_s", "traceback"}
    for rows, (index, point) in zip(got, items):
        (want,) = run_point("servo", base, point, index, 7)
        assert {k: v for k, v in rows[0].items() if k not in ignore} == {
            k: v for k, v in want.items() if k not in ignore
        }


def test_a_batched_points_metrics_are_computed_on_one_blas_thread_as_its_single_runs(monkeypatch):
    """The delay scenario's LQR rows carry the closed loop's spectral radius, whose eigenvalues
    differ in the last digits with the BLAS's thread count: batched, as alone, every metric is
    computed with one BLAS thread (a scenario recording the threads), and the rows agree."""
    import dataclasses

    from threadpoolctl import threadpool_info

    from maglev.scenarios import registry
    from maglev.sweep import run_point, run_points

    delay = registry.get("delay")
    threads: list[int] = []

    def metrics(result):
        threads.extend(pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas")
        return delay.metrics(result)

    monkeypatch.setitem(registry._LOCAL, "delay-recorded", dataclasses.replace(delay, metrics=metrics))
    base = {"duration_s": 0.3, "controller": "lqr"}
    items = [(0, {"delay_ms": 10.0}), (1, {"delay_ms": 14.0})]
    got = run_points("delay-recorded", base, items, 0)
    assert threads and set(threads) == {1}
    for rows, (index, point) in zip(got, items):
        (want,) = run_point("delay-recorded", base, point, index, 0)
        assert rows[0]["spectral_radius"] == want["spectral_radius"]


BATCHED_MODULES = (
    "twin/batch.py",
    "controllers/batched",
    "sim/batch.py",
    "sim/members.py",
    "sim/stepper.py",
    "maglev/gym/vector.py",
    "maglev/sweep/batch.py",
)


def test_the_batched_code_reads_no_private_attribute_of_another_object():
    """The batched forms read the scalar classes' public state only (``x._name`` with x not
    ``self``, or ``getattr(x, "_name")``): a private attribute may change with its class,
    which no test of the batch would notice until the two paths disagree."""
    import ast
    from pathlib import Path

    root = Path(__file__).parent.parent
    files = [p for m in BATCHED_MODULES for p in ((root / m).glob("*.py") if (root / m).is_dir() else [root / m])]
    found = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            private = isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
            if private and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                found.append(f"{path.name}:{node.lineno}: {ast.unparse(node)}")
            if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "getattr" and len(node.args) > 1:
                name = node.args[1]
                if isinstance(name, ast.Constant) and str(name.value).startswith("_"):
                    found.append(f"{path.name}:{node.lineno}: {ast.unparse(node)}")
    assert len(files) >= 10 and found == []
