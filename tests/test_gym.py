"""The Gymnasium environment: Gymnasium's contract, the run loop's physics and status rules,
rewards that rank controllers, observations that carry the state, seeded episodes and domain
randomisation, today's behaviour kept under its options, and both renderings.

Thresholds come from the rewards' definitions (legacy: r ∈ [0, 1], r = 1 − |e|/e_s − w·(u/u_max)²;
shaped: ``maglev.gym.reward``), from the observation's declared scales and from the plant's
physics (the coil's time constant, free fall, the loop's status rules).
"""

import hashlib
import json
import math
import os
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import maglev.gym  # noqa: E402
from maglev.gym import LEGACY, ControllerPolicy, EnvOptions, Normalized, rollout  # noqa: E402
from maglev.gym.observation import CURRENT_SCALE_A, ERROR_SCALE_M, VELOCITY_SCALE_M_S  # noqa: E402
from maglev.sim.config import RunConfig  # noqa: E402
from maglev.sim.fields import nominal_params  # noqa: E402
from maglev.sim.runner import run  # noqa: E402
from maglev.sim.status import DROP_MARGIN_M, LIFT_TIMEOUT_S  # noqa: E402
from maglev.twin.params import PlantParams  # noqa: E402

P = nominal_params()
NORMALISE_WARNING = "symmetric and normalized"  # check_env's advice for a Box action space in physical units
#: the set-point a loop holds to this mean error [mm] (a few ADC counts of 13.8 µm; tests/test_loop.py's
#: settled bound)
HOLD_MM = 0.05


def _env(**fields) -> gymnasium.Env:
    return maglev.gym.make("maglev/Levitation-v0", **fields)


def _legacy(**fields) -> gymnasium.Env:
    """Today's observation, reward and action space (``maglev.gym.LEGACY``)."""
    return _env(**LEGACY, **fields)


AT_9MM = {"setpoint_mm": 9.0, "initial_gap_mm": 9.0}  # reset options: levitating exactly at the set-point


# ---- Gymnasium's contract ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "env_id, fields",
    [
        ("maglev/Levitation-v0", {}),
        ("maglev/Levitation-v0", {"action": "voltage", "rate_hz": 500.0}),
        (
            "maglev/Levitation-v0",
            {"randomization": {"mass_fraction": 0.1, "noise_std_mm": (0.0, 0.01), "max_added_delay_ms": 3.0}},
        ),
        ("maglev/LevitationServo-v0", {}),
        ("maglev/Levitation-v0", LEGACY),
        (
            "maglev/Levitation-v0",
            {"observation": {"privileged": True, "frames": 6}, "command_delay_ms": 8.0, "rate_hz": 250.0},
        ),
        ("maglev/Levitation-v0", {"randomization": "declared", "initial_velocity_mm_s": 30.0}),
    ],
    ids=["default", "voltage-500Hz", "randomised", "servo", "legacy", "privileged-delayed-250Hz", "declared"],
)
def test_check_env_passes(env_id, fields):
    env = gymnasium.make(env_id, **fields)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)  # renderings: their own tests below
    others = [str(w.message) for w in caught if NORMALISE_WARNING not in str(w.message)]
    assert not others


def test_the_normalized_wrapper_answers_check_envs_only_advice():
    env = Normalized(_legacy())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert not [w for w in caught if NORMALISE_WARNING in str(w.message)]
    assert (env.action_space.low[0], env.action_space.high[0]) == (-1.0, 1.0)


def test_the_ids_are_made_without_importing_the_package_first():
    """Gymnasium ≥ 1.0 reads no plugin entry points: ``module:id`` imports the registering module."""
    code = (
        "import gymnasium as gym; env = gym.make('maglev.gym:maglev/LevitationServo-v0'); "
        "print(type(env.unwrapped).__name__, env.unwrapped.options.task)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["LevitationEnv", "servo"]


def test_legacy_spaces_are_the_hardware_ranges_in_si_units():
    current, voltage = _legacy().unwrapped, _legacy(action="voltage").unwrapped
    assert (current.action_space.low[0], current.action_space.high[0]) == (0.0, 3.0)
    assert (voltage.action_space.low[0], voltage.action_space.high[0]) == (-P.voltage_limit_V, P.voltage_limit_V)
    low, high = current.observation_space.low, current.observation_space.high
    # the measured gap spans the 12-bit ADC's ±10 V at 2.83 mm/V about the post; the reference the travel
    assert low[0] == pytest.approx(P.travel_m - 2.83e-3 * (2047 * 20 / 4096)) and high[0] == pytest.approx(
        P.travel_m + 2.83e-3 * 10
    )
    assert (low[2], high[2]) == (0.0, P.travel_m)
    assert current.observation_space.dtype == np.float64


# ---- the run loop, stepped by the environment -----------------------------------------------------
def test_a_controller_through_the_environment_is_the_run_loop_to_the_bit():
    """PIV as a policy on the servo task from the post gives ``maglev run``'s trajectory."""
    env = maglev.gym.make("maglev/LevitationServo-v0", episode_s=1.5, ideal_sensor=True, **LEGACY)
    policy = ControllerPolicy(env, "piv")
    observation, info = env.reset(seed=0)
    policy.reset(observation)
    gaps, commands = [info["gap_m"]], []
    for _ in range(env.unwrapped.options.episode_steps):
        action = policy(observation)
        observation, _, terminated, truncated, info = env.step(action)
        commands.append(action[0])
        gaps.append(info["gap_m"])
    assert truncated and not terminated
    result = run(RunConfig(controller="piv", ideal_sensor=True, duration_s=len(gaps) / 1000.0), progress=False)
    np.testing.assert_array_equal(gaps, result.trace["gap_m"])
    np.testing.assert_array_equal(commands, result.trace["current_cmd_A"][:-1])


def test_the_voltage_action_reaches_the_coil_with_the_current_loop_off():
    """A held voltage V from the post: I(t) = (V/R)·(1 − e^(−t/τ_c)), the coil's own law (the
    ball stays on the post: at 1 A the pull at 14 mm is a quarter of its weight)."""
    env = _legacy(action="voltage", initial="post", ideal_sensor=True)
    env.reset(seed=0)
    volts, tau = 11.0, P.coil_time_constant_s
    for _ in range(60):
        observation, _, terminated, _, info = env.step(np.array([volts]))
        expected = volts / P.resistance_ohm * (1 - math.exp(-info["time_s"] / tau))
        assert info["current_A"] == pytest.approx(expected, rel=1e-6)
        assert observation[3] == volts and not terminated


def test_the_current_loop_moved_into_the_policy_is_the_current_action():
    current, voltage = _legacy(), _legacy(action="voltage")
    gaps = {}
    for name, env in (("current", current), ("voltage", voltage)):
        policy = ControllerPolicy(env, "piv")
        observation, _ = env.reset(seed=3)
        policy.reset(observation)
        gaps[name] = []
        for _ in range(500):
            observation, _, _, _, info = env.step(policy(observation))
            gaps[name].append(info["gap_m"])
    np.testing.assert_array_equal(gaps["current"], gaps["voltage"])


@pytest.mark.parametrize(
    "fields, delays",
    [({"command_delay_ms": 4.0}, {4}), ({"randomization": {"max_added_delay_ms": 9.0}}, set(range(10)))],
    ids=["fixed", "randomised"],
)
def test_a_command_delay_holds_the_action_back_whole_samples(fields, delays):
    """With n samples of delay the coil sees the post's 0 V for n periods, then the voltage."""
    env = _legacy(action="voltage", initial="post", ideal_sensor=True, **fields)
    seen = set()
    for seed in range(8):
        _, info = env.reset(seed=seed)
        n = info["command_delay_samples"]
        currents = [env.step(np.array([11.0]))[4]["current_A"] for _ in range(n + 2)]
        assert currents[:n] == [0.0] * n and currents[n] > 0.0
        seen.add(n)
    assert seen <= delays
    assert seen == delays if len(delays) == 1 else len(seen) > 1  # a randomised delay is drawn, not fixed


# ---- reward, termination, truncation --------------------------------------------------------------
def test_the_legacy_reward_is_its_definition():
    env = _legacy()
    reward = env.unwrapped.options.reward
    policy = ControllerPolicy(env, "piv")
    observation, _ = env.reset(seed=1)
    policy.reset(observation)
    for _ in range(300):
        action = policy(observation)
        observation, r, _, _, info = env.step(action)
        error_mm = (env.unwrapped.reference_m - info["gap_m"]) * 1e3
        u = min(max(action[0], 0.0), 3.0)
        assert r == pytest.approx(
            max(0.0, 1 - abs(error_mm) / reward.error_scale_mm - reward.effort_weight * (u / 3.0) ** 2), abs=1e-12
        )


def _zero_fall_s() -> float:
    """Zero command from equilibrium at 9 mm: the current loop drives −V_max, so the coil current
    reaches 0 within τ_c·ln(1 + R·I_c0/V_max); then at most a free fall to the post."""
    decay = P.coil_time_constant_s * math.log(1 + P.resistance_ohm * P.equilibrium_current_A(0.009) / P.voltage_limit_V)
    return decay + math.sqrt(2 * (P.travel_m - 0.009) / P.gravity_m_s2)


def test_controllers_keep_the_ball_and_beat_zero_and_random_by_the_rewards_margin():
    """N steps of a held ball earn at least N·(1 − HOLD/e_s − w) (|e| ≤ HOLD on average, u ≤ u_max);
    a lost ball earns at most one per step it lived.  The zero and random commands ignore the
    state, so the ball's unstable pole (46.7 rad/s at 9 mm: e-fold every 21 ms) takes it away
    within a quarter second, twelve e-folds (the zero command within ``_zero_fall_s``, 49 ms).
    So a controller beats them by at least N·(1 − HOLD/e_s − w) − 250 steps: more than half the
    episode's maximum N."""
    env = _legacy(episode_s=1.0)
    o = env.unwrapped.options
    n, floor = o.episode_steps, o.episode_steps * (1 - HOLD_MM / o.reward.error_scale_mm - o.reward.effort_weight)
    env.action_space.seed(0)
    poor = {
        "zero": rollout(env, lambda obs: np.zeros(1), seed=11, options=AT_9MM),
        "random": rollout(env, lambda obs: env.action_space.sample(), seed=11, options=AT_9MM),
    }
    assert poor["zero"].steps * o.dt <= _zero_fall_s() + 2 * o.dt
    for name in ("piv", "lqr", "eimc"):
        episode = rollout(env, ControllerPolicy(env, name), seed=11, options=AT_9MM)
        assert (episode.steps, episode.truncated, episode.status) == (n, True, "ok"), name
        assert episode.episode_return >= floor, name
        for bad in poor.values():
            assert bad.terminated and bad.status in ("ball_dropped", "hit_magnet")
            assert bad.steps <= 250 and bad.episode_return <= bad.steps
            assert episode.episode_return - bad.episode_return >= n / 2


def test_a_zero_command_from_levitation_drops_the_ball_and_ends_the_episode():
    env = _legacy()
    env.reset(seed=2, options=AT_9MM)
    for k in range(1, 1000):  # noqa: B007 (k, the steps taken, is read after the loop)
        _, r, terminated, truncated, info = env.step(np.zeros(1))
        if terminated:
            break
    assert info["status"] == "ball_dropped" and "fell back" in info["message"]
    assert r == 0.0 and not truncated and k * 1e-3 <= _zero_fall_s() + 2e-3
    with pytest.raises(RuntimeError, match="ball_dropped"):
        env.step(np.zeros(1))


def test_a_ball_resting_on_the_post_is_lost_only_when_the_run_loop_says_so():
    """From the post the reference slews up at 5 mm/s: it is DROP_MARGIN (1 mm) above the post
    after 0.2 s, and the twin reports the ball lost LIFT_TIMEOUT (1 s) later, not before."""
    env = _legacy(initial="post", episode_s=2.0)
    env.reset(seed=0)
    lost_after_s = DROP_MARGIN_M / 5e-3 + LIFT_TIMEOUT_S
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.zeros(1))
    assert info["status"] == "ball_dropped" and "did not lift off" in info["message"]
    assert lost_after_s <= info["time_s"] <= lost_after_s + 2e-3


def test_full_current_from_levitation_strikes_the_magnet():
    env = _env()  # a = 1: 3 A
    env.reset(seed=0, options=AT_9MM)
    terminated, steps = False, 0
    while not terminated and steps < 500:
        _, r, terminated, _, info = env.step(np.array([1.0]))
        steps += 1
    assert info["status"] == "hit_magnet" and r == -env.unwrapped.options.reward.termination_cost


def test_a_non_finite_action_is_divergence_and_the_plant_is_not_stepped():
    env = _env()
    observation, info = env.reset(seed=0)
    after, r, terminated, _, stepped = env.step(np.array([math.nan]))
    assert terminated and stepped["status"] == "diverged" and r == -env.unwrapped.options.reward.termination_cost
    assert stepped["time_s"] == info["time_s"] and np.array_equal(after, observation)


def test_the_episode_is_truncated_at_its_length():
    env = _env(episode_s=0.25, rate_hz=500.0)
    episode = rollout(env, ControllerPolicy(env, "piv"), seed=4)
    assert (episode.steps, episode.truncated, episode.terminated) == (125, True, False)
    with pytest.raises(RuntimeError, match="truncated"):
        env.step(np.ones(1))


# ---- seeding and domain randomisation ------------------------------------------------------------
def _episode(env, seed: int, steps: int = 300):
    """PIV with a seeded random dither: the observations and rewards of ``steps`` steps."""
    env.action_space.seed(seed)
    policy = ControllerPolicy(env, "piv")
    observation, info = env.reset(seed=seed)
    policy.reset(observation)
    out = [observation]
    space = env.action_space
    for _ in range(steps):
        action = policy(observation) + 0.05 * (space.sample() - (space.low + space.high) / 2)
        observation, r, terminated, truncated, _ = env.step(action)
        out.append(np.append(observation, r))
        if terminated or truncated:
            break
    return info, np.concatenate(out)


RANDOMISED = {
    "mass_fraction": 0.2,
    "km_fraction": 0.1,
    "coil_resistance_fraction": 0.15,
    "inductance_fraction": 0.05,
    "noise_std_mm": (0.001, 0.02),
    "max_added_delay_ms": 5.0,
}


@pytest.mark.parametrize("fields", [{}, {"randomization": RANDOMISED}], ids=["nominal", "randomised"])
def test_the_same_seed_gives_the_same_episode(fields):
    first_info, first = _episode(_env(**fields), seed=21)
    second_info, second = _episode(_env(**fields), seed=21)
    np.testing.assert_array_equal(first, second)
    assert first_info == second_info
    other_info, _ = _episode(_env(**fields), seed=22)
    assert (
        other_info["setpoint_m"] != first_info["setpoint_m"] and other_info["sensor_seed"] != first_info["sensor_seed"]
    )


def test_domain_randomisation_changes_the_plant_within_its_ranges():
    env = _env(randomization=RANDOMISED)
    raw = env.unwrapped
    draws = []
    for seed in range(12):
        _, info = env.reset(seed=seed)
        model_params = PlantParams.from_model(raw.plant.model)  # the model itself carries the draw
        for name, fraction in (
            ("mass_kg", "mass_fraction"),
            ("km", "km_fraction"),
            ("coil_resistance_ohm", "coil_resistance_fraction"),
            ("inductance_H", "inductance_fraction"),
        ):
            value, nominal = getattr(model_params, name), getattr(P, name)
            assert value == pytest.approx(info["plant"][name], rel=1e-12)
            assert abs(value / nominal - 1) <= RANDOMISED[fraction] + 1e-12, name
        assert 1e-6 <= info["noise_std_m"] <= 20e-6 and 0 <= info["command_delay_samples"] <= 5
        # levitating in the drawn plant's own equilibrium: I = x_0·√(2·M_b·g/K_m)
        assert info["current_A"] == pytest.approx(model_params.equilibrium_current_A(info["initial_gap_m"]), rel=1e-12)
        draws.append(
            (
                model_params.mass_kg,
                model_params.km,
                model_params.coil_resistance_ohm,
                model_params.inductance_H,
                info["noise_std_m"],
                info["command_delay_samples"],
            )
        )
    assert all(len(set(column)) > 1 for column in zip(*draws))  # each one is drawn, not fixed


def test_switching_randomisation_on_leaves_the_episodes_other_draws_alone():
    _, nominal = _env().reset(seed=8)
    _, randomised = _env(randomization=RANDOMISED).reset(seed=8)
    assert (nominal["setpoint_m"], nominal["sensor_seed"]) == (randomised["setpoint_m"], randomised["sensor_seed"])
    assert nominal["plant"] != randomised["plant"]


# ---- options ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "fields, named",
    [
        ({"task": "hover"}, "task"),
        ({"action": "force"}, "action"),
        ({"rate_hz": 750.0}, "rate_hz"),
        ({"episode_s": 0.0}, "episode_s"),
        ({"setpoint_mm": (11.0, 7.0)}, "setpoint_mm"),
        ({"setpoint_mm": 13.5}, "setpoint_mm"),
        ({"task": "servo", "setpoint_mm": 12.0}, "setpoint_mm"),
        ({"command_delay_ms": 1.5}, "command_delay_ms"),
        ({"noise_std_mm": -1.0}, "noise_std_mm"),
        ({"reward": {"error_scale_mm": 0.0}}, "error_scale_mm"),
        ({"reward": {"gain": 1.0}}, "reward"),
        ({"randomization": {"mass_fraction": 1.0}}, "mass_fraction"),
        ({"randomization": {"noise_std_mm": (0.02, 0.01)}}, "noise_std_mm"),
        ({"randomization": {"sensor_offset_mm": 5.0}}, "sensor_offset_mm"),
        ({"randomization": "some"}, "randomization"),
        ({"action_units": "amperes"}, "action_units"),
        ({"observation": "full"}, "observation"),
        ({"observation": {"frames": 0}}, "frames"),
        ({"observation": {"kind": "legacy", "frames": 2}}, "legacy"),
        ({"initial_velocity_mm_s": -1.0}, "initial_velocity_mm_s"),
        ({"reward": "sparse"}, "reward"),
        ({"reward": {"kind": "dense"}}, "kind"),
        ({"reward": {"termination_cost": -1.0}}, "termination_cost"),
        ({"reward": {1: 2.0}}, "reward"),
        # a delay the observation's slots cannot hold, settled or given
        ({"command_delay_ms": 60.0, "randomization": {"max_added_delay_ms": 60.0}}, "observation.max_delay_ms"),
        # a user's braces stay the user's (the error's field names are formatted into it)
        ({"plant": {"force_exponent": "{"}}, "plant['force_exponent']='{': must be a number"),
        ({"observation": {"frames": "{x}"}}, "observation.frames='{x}'"),
        # a misspelt option: named, with the options there are
        ({"setpont_mm": 9.0}, "setpont_mm: no such option; allowed: task, action, action_units"),
    ],
)
def test_a_bad_option_is_refused_naming_it(fields, named):
    """A ValueError (a FieldError) naming the field, as Python names it, whatever text it holds."""
    with pytest.raises(ValueError, match=re.escape(named)):
        EnvOptions(**fields)


def test_numpy_numbers_are_the_numbers_they_hold():
    """A hyper-parameter search hands numpy scalars: each is taken as the number it is (an
    integer as an int), while true/false and a float where a whole number belongs stay refused."""
    options = EnvOptions(
        observation={"frames": np.int64(8), "preview_samples": np.int32(2)},
        setpoint_mm=(np.float32(8.0), np.int64(10)),
        noise_std_mm=np.float64(0.002),
        render_width_px=np.int16(320),
    )
    assert options.observation.frames == 8 and type(options.observation.frames) is int
    assert options.setpoint_mm == (8.0, 10.0) and options.render_width_px == 320
    assert options == EnvOptions(
        observation={"frames": 8, "preview_samples": 2}, setpoint_mm=(8, 10), noise_std_mm=0.002, render_width_px=320
    )
    for refused in ({"observation": {"frames": np.float64(8.0)}}, {"render_width_px": np.bool_(True)}):
        with pytest.raises(ValueError, match="whole number"):
            EnvOptions(**refused)


@pytest.mark.parametrize(
    "options, named",
    [
        ({"colour": 1}, "colour"),
        ({"setpoint_mm": 13.9}, r"setpoint_mm=13\.9: must put the set-points"),  # the value given, not a pair
        ({"initial_gap_mm": 0.0}, "initial_gap_mm"),
        ({"initial": "magnet"}, "initial"),
    ],
)
def test_a_bad_reset_option_is_refused_naming_it(options, named):
    with pytest.raises(ValueError, match=named):
        _env().reset(seed=0, options=options)


@pytest.mark.parametrize(
    "controller, params, named",
    [("eimcc", None, "controller = 'eimcc': must be one of eimc, piv"), ("piv", {"kp": 1.0}, "controller.kp")],
)
def test_a_controller_policy_of_a_bad_name_or_parameter_is_one_config_error(controller, params, named):
    """As a run names them (``maglev.ConfigError``, one line), not pydantic's report."""
    import maglev

    with pytest.raises(maglev.ConfigError, match=re.escape(named)) as error:
        ControllerPolicy(_env(), controller, params)
    assert "\n" not in str(error.value) and "pydantic" not in str(error.value)


@pytest.mark.parametrize("action", [0.1, np.array([0.1, 0.2]), [0.0, 0.0], ["x"]])
def test_an_action_that_is_not_one_number_in_an_array_is_refused_naming_the_space(action):
    """A scalar, two numbers or text: a ValueError naming the action space's shape, where a
    scalar had raised "'float' object is not subscriptable" and a second number was ignored."""
    env = _env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"must be an array of shape \(1,\), as action_space Box"):
        env.step(action)


def test_the_vector_envs_actions_must_be_one_number_a_member():
    from maglev.gym.vector import BATCHED_FROM, LevitationVectorEnv

    for batched in (True, False):
        vector = LevitationVectorEnv(BATCHED_FROM, batched=batched)
        vector.reset(seed=0)
        vector.step(np.zeros(BATCHED_FROM))  # (n,) and (n, 1) are one number a member
        vector.step(np.zeros((BATCHED_FROM, 1)))
        with pytest.raises(ValueError, match=rf"actions of shape \({BATCHED_FROM}, 2\); action_space is Box"):
            vector.step(np.zeros((BATCHED_FROM, 2)))  # a second column had been ignored (batched)


def test_the_normalized_maps_are_the_physical_ranges():
    env = Normalized(_legacy())
    assert np.allclose(env.to_normalized([0.0, 0.0, 0.0, 0.0]), [-1, -1, -1, -1])
    assert np.allclose(env.to_normalized([P.travel_m, 3.0, P.travel_m, 3.0]), [1, 1, 1, 1])
    assert env.action_to_physical([-1.0])[0] == 0.0 and env.action_to_physical([1.0])[0] == 3.0
    raw = _legacy()
    observation, _ = env.reset(seed=6)
    raw_observation, _ = raw.reset(seed=6)
    np.testing.assert_allclose(env.to_physical(observation), raw_observation, rtol=1e-12)
    _, r, *_ = env.step(np.array([0.0]))  # 1.5 A
    _, raw_r, *_ = raw.step(np.array([1.5]))
    assert r == raw_r


# ---- rendering -------------------------------------------------------------------------------------
RGB = """
import json, numpy as np, gymnasium as gym, maglev.gym
from maglev.gym.render import RenderUnavailable
try:
    env = gym.make("maglev/Levitation-v0", render_mode="rgb_array", render_width_px=320, render_height_px=240)
    env.reset(seed=0, options={"setpoint_mm": 7.0, "initial_gap_mm": 7.0})
    high = env.render()
except RenderUnavailable as error:
    print(json.dumps({"skip": str(error)}))
    raise SystemExit(0)
env.reset(seed=0, options={"initial": "post"})
low = env.render()
def ball_row(frame):  # the steel ball is the brightest thing in the scene
    rows, _ = np.nonzero(frame.mean(axis=2) > 150)
    return float(rows.mean())
print(json.dumps({"shape": high.shape, "dtype": str(high.dtype), "high": ball_row(high), "low": ball_row(low)}))
env.close()
"""


def test_rgb_array_renders_the_ball_at_its_gap():
    proc = subprocess.run(
        [sys.executable, "-c", RGB], capture_output=True, text=True, timeout=120, env=os.environ | {"MUJOCO_GL": "egl"}
    )  # before mujoco is imported: a new process
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if "skip" in out:
        pytest.skip(f"no EGL here: {out['skip']}")
    assert out["shape"] == [240, 320, 3] and out["dtype"] == "uint8"
    # on the post, 7 mm farther from the magnet: the ball is lower in the image (rows grow downward)
    assert out["low"] > out["high"] + 5


def test_human_rendering_serves_meshcat_on_loopback_and_close_stops_it():
    pytest.importorskip("meshcat")
    env = _legacy(render_mode="human", episode_s=0.1)
    raw = env.unwrapped
    try:
        env.reset(seed=0)
        for _ in range(50):  # paced to real time: 50 ms
            env.step(np.array([1.3]))
        assert raw.viewer_url.startswith("http://127.0.0.1:")
        pid = raw.viewer.server.pid
        assert os.path.exists(f"/proc/{pid}")
    finally:
        env.close()
    assert not os.path.exists(f"/proc/{pid}") and raw.viewer is None


# ---- today's behaviour, kept under its options -----------------------------------------------------
#: sha256 of two seeded, dithered PIV episodes of 300 steps (observations, rewards, ends, true gaps),
#: recorded with the environment as it was before issue 27 (commit bfb8aac), before the new options
LEGACY_DIGESTS = {
    "default": "4d34b6dbe3c504e3d97c7ca72750d262e76603a52703cfa7c65d17189c083b5b",
    "voltage-500Hz": "a637406400a892a7dcca85bc9992e40fdcd16de4abb57b4e62ed9821f284c420",
    "randomised": "cd9b8e723dc1213c4b6dc03e109156ada78f3d0b8c65344dd11dbd677530aa8e",
    "servo": "6499319a46276ca90e722fa754fa42d3ecc7dffacf426ce99940b1d4da2c81fb",
}
LEGACY_CASES = {
    "default": ("maglev/Levitation-v0", {}),
    "voltage-500Hz": ("maglev/Levitation-v0", {"action": "voltage", "rate_hz": 500.0}),
    "randomised": (
        "maglev/Levitation-v0",
        {
            "randomization": {
                "mass_fraction": 0.2,
                "km_fraction": 0.1,
                "noise_std_mm": (0.001, 0.02),
                "max_added_delay_ms": 3.0,
            }
        },
    ),
    "servo": ("maglev/LevitationServo-v0", {"episode_s": 0.4}),
}


@pytest.mark.parametrize("case", sorted(LEGACY_CASES))
def test_the_legacy_options_step_as_the_environment_did_before_to_the_bit(case):
    env_id, fields = LEGACY_CASES[case]
    env = maglev.gym.make(env_id, **fields, **LEGACY)
    low, high = env.action_space.low[0], env.action_space.high[0]
    rng = np.random.default_rng(7)
    digest = hashlib.sha256()
    for seed in (3, 4):
        policy = ControllerPolicy(env, "piv")
        observation, _ = env.reset(seed=seed)
        policy.reset(observation)
        digest.update(np.asarray(observation, dtype=np.float64).tobytes())
        for _ in range(300):
            action = policy(observation) + 0.05 * (high - low) * rng.uniform(-1, 1)
            observation, r, terminated, truncated, info = env.step(action)
            digest.update(observation.tobytes() + np.array([r, terminated, truncated, info["gap_m"]]).tobytes())
            if terminated or truncated:
                break
    assert digest.hexdigest() == LEGACY_DIGESTS[case]


def test_the_ids_register_their_episodes_length_as_a_time_limit():
    assert gymnasium.spec("maglev/Levitation-v0").max_episode_steps == 2000
    assert gymnasium.spec("maglev/LevitationServo-v0").max_episode_steps == 10_000
    env = maglev.gym.make("maglev/Levitation-v0", episode_s=0.5, rate_hz=250.0)
    assert env.spec.max_episode_steps == 125
    episode = rollout(env, ControllerPolicy(env, "lqr"), seed=0)
    assert (episode.steps, episode.truncated, episode.held, episode.episode_steps) == (125, True, True, 125)


# ---- the observation ---------------------------------------------------------------------------------
def test_the_default_observation_is_the_scaled_history_of_the_readings():
    """At rest at the set-point: zero error and differences, the current at I_c0, the commands
    the held current; then each component follows its declared scale."""
    env = _env(ideal_sensor=True)
    raw = env.unwrapped
    observation, info = env.reset(seed=0, options=AT_9MM)
    k, slots = raw.options.observation.frames, raw.options.observation.delay_slots
    assert observation.shape == (3 * k + 1 + slots + 1,) == env.observation_space.shape
    assert observation.dtype == env.observation_space.dtype == np.float32
    current = P.equilibrium_current_A(0.009)
    half = P.travel_m / 2
    expected = [(0.009 - half) / half, 0.0] + [0.0] * (k - 1)
    expected += [(current - CURRENT_SCALE_A) / CURRENT_SCALE_A] * k + [(current - 1.5) / 1.5] * k
    expected += [0.0] * slots + [0.0]  # no delay: nothing pending, ñ = 0
    np.testing.assert_allclose(observation, expected, atol=1e-6)
    gaps = [info["gap_m"]]
    for a in (0.4, -0.2, 0.1):
        observation, _, _, _, info = env.step(np.array([a]))
        gaps.append(info["gap_m"])
    assert observation[1] == pytest.approx((0.009 - gaps[-1]) / ERROR_SCALE_M, abs=1e-6)
    dt = raw.options.dt
    for j in range(1, k):  # the backward differences, newest first, as velocities over V
        assert observation[1 + j] == pytest.approx((gaps[-j] - gaps[-j - 1]) / (VELOCITY_SCALE_M_S * dt), abs=1e-5)
    np.testing.assert_allclose(observation[2 * k + 1 : 2 * k + 4], [0.1, -0.2, 0.4], atol=1e-7)  # newest first


def test_the_delay_line_preview_and_privileged_components():
    env = _env(command_delay_ms=3.0, observation={"preview_samples": 5, "privileged": True}, initial_velocity_mm_s=40.0)
    observation, info = env.reset(seed=2)
    k = env.unwrapped.options.observation.frames
    assert observation.shape == (3 * k + 1 + 4 + 1 + 5 + 1,)  # τ_max = 4 ms: four 1 ms slots and ñ
    assert observation[-1] == pytest.approx(info["initial_velocity_m_s"] / VELOCITY_SCALE_M_S, rel=1e-6)
    assert 0 < abs(info["initial_velocity_m_s"]) <= 0.040
    np.testing.assert_array_equal(observation[-6:-1], 0.0)  # a set-point ahead: no change in the reference
    for a in (0.3, -0.3, 0.6):
        observation, *_ = env.step(np.array([a]))
    delay_block = observation[3 * k + 1 : 3 * k + 6]
    # oldest first: the first reaches the loop next; nothing pending beyond 3 ms; ñ = 3 ms / 4 ms
    np.testing.assert_allclose(delay_block, [0.3, -0.3, 0.6, 0.0, 0.75], atol=1e-7)
    servo = maglev.gym.make("maglev/LevitationServo-v0", observation={"preview_samples": 3}, episode_s=1.0)
    observation, _ = servo.reset(seed=0)
    reference = servo.unwrapped._reference
    np.testing.assert_allclose(observation[-3:], (np.array(reference[1:4]) - reference[0]) / ERROR_SCALE_M)


def test_the_normalized_action_spans_the_command_range():
    env = _env()
    assert (env.action_space.low[0], env.action_space.high[0]) == (-1.0, 1.0)
    env.reset(seed=0)
    for a, amperes in ((-1.0, 0.0), (1.0, 3.0), (0.0, 1.5)):
        env.step(np.array([a]))
        assert env.unwrapped.measurement[3] == amperes


def _clone_lqr(env, seeds, dither: float):
    """Least squares u ≈ W·o + b from LQR's actions on dithered LQR episodes (in the env's units)."""
    rng = np.random.default_rng(0)
    rows, targets = [], []
    for seed in seeds:
        policy = ControllerPolicy(env, "lqr")
        observation, _ = env.reset(seed=seed)
        policy.reset(observation)
        truncated = terminated = False
        while not (terminated or truncated):
            action = policy(observation)
            rows.append(np.append(observation, 1.0))
            targets.append(action[0])
            observation, _, terminated, truncated, _ = env.step(action + dither * rng.standard_normal(1))
    w, *_ = np.linalg.lstsq(np.array(rows), np.array(targets), rcond=None)
    return lambda observation: np.array([w[:-1] @ observation + w[-1]])


def test_an_lqr_clone_holds_the_ball_from_the_default_observation_but_not_from_one_frame():
    """The issue's behaviour-cloning check: LQR's law is a function of the plant's state, which
    the default observation carries; a linear law on today's one frame (y, I_m, r, u_{k−1}) has
    no velocity and is barely stable (issue 27: spectral radius 0.982), so it loses the ball.
    The dither is the same 0.03 A in both (0.02 of the normalised half-range of 1.5 A)."""
    held = {}
    for name, env, dither in ((("default"), _env(), 0.02), ("legacy", _legacy(), 0.03)):
        clone = _clone_lqr(env, range(10), dither)
        episodes = [rollout(env, clone, seed=seed) for seed in range(100, 110)]
        held[name] = sum(e.held for e in episodes)
        if name == "default":
            assert min(e.mean_abs_error_mm for e in episodes) < HOLD_MM
    assert held["default"] == 10
    assert held["legacy"] <= 5


# ---- the shaped reward ---------------------------------------------------------------------------------
def test_the_shaped_reward_has_a_gradient_at_several_millimetres_and_a_loss_is_worst():
    reward = EnvOptions().reward
    values = [reward(e * 1e-3, 0.43) for e in (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)]
    assert all(a > b for a, b in zip(values, values[1:]))  # strictly better nearer, at every distance
    legacy = EnvOptions(reward="legacy").reward
    assert legacy(2e-3, 0.43) == legacy(4e-3, 0.43) == 0.0  # today's: flat beyond 1 mm
    floor = 1 - reward.tracking_weight - reward.rate_weight - reward.effort_weight
    assert min(reward(14e-3, 1.0, 1.0), *values) >= floor > 0 > reward.lost  # a held step always beats a lost one
    assert reward(0.0, 0.0, 0.5) == pytest.approx(1 - reward.rate_weight * 0.25)
    assert values[0] == pytest.approx(1 - reward.effort_weight * 0.43**2)


@pytest.mark.parametrize("kind", ["shaped", "legacy"])
def test_the_reward_of_arrays_is_the_reward_of_each_element_bit_for_bit(kind):
    """The vector environment rewards its members in one call: each element must be the float
    call's, to the last bit, across the errors, efforts and rates a run meets and beyond them
    (NaN, ±inf, subnormal, huge), or a batched member's return would drift from its single run's."""
    reward = EnvOptions(reward=kind).reward
    rng = np.random.default_rng(7)
    special = [0.0, -0.0, 5e-324, 1e-300, 1e300, math.inf, -math.inf, math.nan]
    error = np.concatenate([rng.normal(0.0, 2e-3, 200), special, rng.normal(0.0, 1e-5, 8)])
    fraction = np.concatenate([rng.uniform(-1.5, 1.5, 200), rng.uniform(-1, 1, 8), special])
    rate = rng.uniform(-2.0, 2.0, error.size)
    with np.errstate(all="ignore"):  # inf − inf: NaN, as the float arithmetic gives it
        batched = reward(error, fraction, rate)
    one_by_one = np.array([reward(e, f, r) for e, f, r in zip(error.tolist(), fraction.tolist(), rate.tolist())])
    assert batched.shape == error.shape
    np.testing.assert_array_equal(batched.view(np.int64), one_by_one.view(np.int64))  # the bits, NaNs included


def test_the_shaped_reward_is_its_definition_along_an_episode():
    env = _env()
    reward = env.unwrapped.options.reward
    policy = ControllerPolicy(env, "piv")
    observation, _ = env.reset(seed=1)
    policy.reset(observation)
    previous = env.unwrapped.measurement[3]
    for _ in range(200):
        action = policy(observation)
        observation, r, _, _, info = env.step(action)
        e, u = env.unwrapped.reference_m - info["gap_m"], env.unwrapped.measurement[3]
        h = (math.sqrt(e**2 + 1e-10) - 1e-5) / 1e-3
        expected = 1 - 0.8 * h / (1 + h) - 0.1 * ((u - previous) / 3) ** 2 - 0.05 * (u / 3) ** 2
        assert r == pytest.approx(expected, abs=1e-12) and reward.smoothing_mm == 0.01
        previous = u


# ---- one observation space for every option a policy is evaluated under --------------------------------
def test_one_observation_space_at_every_rate_delay_and_randomisation():
    """The space (shape, bounds, float32) is the same whatever the rate, the delay or the
    randomisation, so a policy trained under one is run under another."""
    spaces = [
        _env(**fields).observation_space
        for fields in (
            {},
            {"rate_hz": 500.0},
            {"rate_hz": 250.0},
            {"command_delay_ms": 2.0},
            {"randomization": "declared"},
            {"randomization": "declared", "command_delay_ms": 2.0},
        )
    ]
    assert all(space == spaces[0] for space in spaces) and spaces[0].dtype == np.float32
    assert _env().action_space.dtype == np.float32
    longer = {"command_delay_ms": 3.0, "randomization": {"max_added_delay_ms": 2.0}}  # up to 5 ms
    with pytest.raises(ValueError) as refused:  # beyond a declared τ_max: refused, not truncated
        EnvOptions(**longer, observation={"max_delay_ms": 4.0})
    assert str(refused.value) == (
        "observation.max_delay_ms=4.0: the command delay here reaches 5 ms (command_delay_ms plus "
        "randomization.max_added_delay_ms): give 5 ms or more"
    )
    assert _env(**longer).observation_space.shape == (spaces[0].shape[0] + 1,)  # undeclared: its own 5 ms


@pytest.mark.parametrize("rate_hz, delay_ms", [(1000.0, 2.0), (500.0, 2.0), (250.0, 4.0)])
def test_the_delay_block_is_the_delay_line_on_the_physics_steps_grid(rate_hz, delay_ms):
    """Slot s is the command the loop applies over [t + s·h, t + (s+1)·h), h = 1 ms: at 1 kHz
    a 2 ms delay is the last two commands, at 500 Hz the last one twice (it lasts 2 ms); ñ is
    the delay over τ_max = 4 ms at every rate."""
    env = _env(rate_hz=rate_hz, command_delay_ms=delay_ms)
    env.reset(seed=0)
    k = env.unwrapped.options.observation.frames
    for a in (0.5, -0.25, 0.75):
        observation, *_ = env.step(np.array([a], dtype=np.float32))
    n_d = round(delay_ms * rate_hz / 1000)  # samples of delay
    per = round(1000 / rate_hz)  # 1 ms slots per sample
    sent = [0.5, -0.25, 0.75]
    pending = sent[len(sent) - n_d :]  # oldest first
    expected = [pending[s // per] if s // per < n_d else 0.0 for s in range(4)] + [delay_ms / 4.0]
    np.testing.assert_allclose(observation[3 * k + 1 : 3 * k + 6], expected, atol=1e-7)


def test_a_held_ball_reads_about_one_in_every_component():
    """The docs' claim on the scales: LQR holding the ball, every component within ±1."""
    env = _env()
    episode_max = np.zeros(env.observation_space.shape)
    for seed in (0, 1):
        policy = ControllerPolicy(env, "lqr")
        observation, _ = env.reset(seed=seed)
        policy.reset(observation)
        terminated = truncated = False
        while not (terminated or truncated):
            episode_max = np.maximum(episode_max, np.abs(observation))
            observation, _, terminated, truncated, _ = env.step(policy(observation))
        assert truncated and not terminated
    assert episode_max.max() <= 1.0


# ---- Stable-Baselines3's door to the batched vector environment --------------------------------------------
def _sb3():
    """Stable-Baselines3 is the ``[rl]`` extra's, not ``[test]``'s: skip where it is absent (the
    tests that call this are marked ``rl``; CI installs the extra and runs them with the slow ones)."""
    return pytest.importorskip("stable_baselines3")


@pytest.mark.rl
@pytest.mark.parametrize("batched", [True, False], ids=["batched", "one after the other"])
def test_sb3_vec_env_is_dummy_vec_env_of_single_envs(batched):
    """SB3's own reference semantics, DummyVecEnv over single environments seeded alike: the
    same observations, rewards, dones, terminal observations, truncation flags and reset infos
    through episodes that end (a short episode, random pushes that lose some balls)."""
    _sb3()
    from stable_baselines3.common.vec_env import DummyVecEnv

    from maglev.gym import sb3_vec_env

    n, fields = 8, {"episode_s": 0.04}
    ours = sb3_vec_env(n, seed=5, monitor=False, batched=batched, **fields)
    reference = DummyVecEnv([lambda: _env(**fields) for _ in range(n)])
    reference.seed(5)
    np.testing.assert_array_equal(ours.reset(), reference.reset())
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(120):
        actions = rng.uniform(-0.6, 0.9, (n, 1)).astype(np.float32)
        obs, rewards, dones, infos = ours.step(actions)
        obs_ref, rewards_ref, dones_ref, infos_ref = reference.step(actions)
        np.testing.assert_array_equal(obs, obs_ref)
        np.testing.assert_array_equal(rewards, rewards_ref)
        np.testing.assert_array_equal(dones, dones_ref)
        assert obs.dtype == obs_ref.dtype == np.float32 and rewards.dtype == rewards_ref.dtype
        for mine, theirs in zip(infos, infos_ref):
            assert mine.keys() == theirs.keys()
            assert mine["TimeLimit.truncated"] == theirs["TimeLimit.truncated"]
            if "terminal_observation" in theirs:
                np.testing.assert_array_equal(mine["terminal_observation"], theirs["terminal_observation"])
        for mine, theirs in zip(ours.reset_infos, reference.reset_infos):
            assert mine["setpoint_m"] == theirs["setpoint_m"] and mine["sensor_seed"] == theirs["sensor_seed"]
        ended += int(dones.sum())
    assert ended >= n  # every member ended at least once (40-step episodes)


def test_a_partial_reset_resets_only_its_members_and_refuses_a_bad_mask():
    from maglev.gym.vector import LevitationVectorEnv

    vector = LevitationVectorEnv(3)
    with pytest.raises(ValueError, match="every member"):  # nothing to go on with yet
        vector.reset(seed=0, options={"reset_mask": np.array([True, False, True])})
    first, _ = vector.reset(seed=0)
    stepped, *_ = vector.step(np.zeros((3, 1), dtype=np.float32))
    again, infos = vector.reset(seed=[None, 7, None], options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(again[[0, 2]], stepped[[0, 2]])  # the others went on
    assert infos["_setpoint_m"].tolist() == [False, True, False]
    assert infos["setpoint_m"][1] == _env().reset(seed=7)[1]["setpoint_m"]
    for bad in (np.array([1, 0, 1]), np.array([True, False])):
        with pytest.raises(ValueError, match="reset_mask"):
            vector.reset(options={"reset_mask": bad})


@pytest.mark.rl
def test_sb3_checks_pass_and_ppo_trains_on_the_batched_env():
    """SB3's env checker on the environment (no warning: float32 spaces, normalised action),
    and PPO on ``sb3_vec_env`` under SB3's NaN guard and monitor."""
    _sb3()
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.vec_env import VecCheckNan

    from maglev.gym import sb3_vec_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(_env(), warn=True)
    assert not [str(w.message) for w in caught]
    venv = VecCheckNan(sb3_vec_env(8, seed=0, episode_s=0.1), raise_exception=True)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.learn(512)
    assert model.num_timesteps == 512 and len(model.ep_info_buffer) >= 8  # 100-step episodes ended


# ---- the benchmark ------------------------------------------------------------------------------------------
def test_the_score_is_zero_for_random_and_one_for_lqr_on_the_same_episodes():
    """LQR as a controller object of the user's (not the baseline's own path) scores exactly 1,
    so the baselines ran on the very episodes the policy did; the same LQR told a set-point
    1 mm off holds the ball its whole length, but not within the 0.5 mm band: not held."""
    from maglev.gym.benchmark import EPISODE_SEEDS, benchmark
    from maglev.gym.evaluate import HELD_BAND_MM
    from maglev.sim.build import build_controller

    class Offset:
        """LQR told the set-point is ``shift_m`` farther than it is."""

        def __init__(self, shift_m):
            self.inner, self.shift_m = build_controller(RunConfig(controller="lqr")), shift_m
            self.dt = self.inner.dt

        def reset(self, y):
            self.inner.reset(y)

        def step(self, t, r, y):
            return self.inner.step(t, r + self.shift_m, y)

    same = benchmark(Offset(0.0), episodes=2)
    assert [e.seed for e in same.episodes] == list(EPISODE_SEEDS[:2])
    assert same.score == pytest.approx(1.0, abs=1e-12) and same.held == 2
    off = benchmark(Offset(1e-3), episodes=2)
    assert all(e.truncated and e.status == "ok" for e in off.episodes)  # ran its whole length, the ball up ...
    assert off.held == 0 and min(e.final_max_abs_error_mm for e in off.episodes) > HELD_BAND_MM  # ... 1 mm off
    assert 0 < off.score < 1
    random = benchmark("random", episodes=2)
    assert random.score == 0.0 and random.held == 0


def test_the_registered_ids_carry_a_reward_threshold_lqr_passes_and_random_does_not():
    from maglev.gym.benchmark import EPISODE_SEEDS

    spec = gymnasium.spec("maglev/Levitation-v0")
    env = maglev.gym.make("maglev/Levitation-v0")
    per_step = spec.reward_threshold / spec.max_episode_steps
    assert 0.9 < per_step < 0.95  # a ball held 0.1 mm off: 1 − 0.8·0.083 − 0.05·(1.57/3)²
    assert gymnasium.spec("maglev/LevitationServo-v0").reward_threshold > 0
    lqr = rollout(env, ControllerPolicy(env, "lqr"), seed=EPISODE_SEEDS[0])
    env.action_space.seed(0)
    random = rollout(env, lambda observation: env.action_space.sample(), seed=EPISODE_SEEDS[0])
    assert lqr.episode_return > spec.reward_threshold > random.episode_return


def test_a_policy_of_another_observation_is_refused_in_one_line():
    from maglev.gym.benchmark import benchmark

    class Other:
        observation_space = gymnasium.spaces.Box(-1, 1, (13,), np.float32)
        action_space = gymnasium.spaces.Box(-1, 1, (1,), np.float32)
        rate_hz = 250.0

        def predict(self, observation, deterministic=True):
            return np.zeros(1), None

    with pytest.raises(ValueError, match=r"trained at 250 Hz.*\(13,\).*\(18,\)") as refused:
        benchmark(Other(), episodes=1)
    assert "\n" not in str(refused.value)
    with pytest.raises(ValueError, match="variant"):
        benchmark("lqr", "1kHz")
    with pytest.raises(ValueError, match="rate_hz"):
        benchmark("lqr", rate_hz=500.0)


# ---- the recipe -----------------------------------------------------------------------------------------------
@pytest.mark.rl
def test_training_one_algorithm_leaves_the_settings_of_the_next_as_they_were(tmp_path):
    """SAC and TD3 share their settings; SB3 writes into the policy_kwargs it is given (SAC adds
    use_sde, which TD3's policy refuses): the leaderboard trains them one after the other."""
    _sb3()
    import copy

    from maglev.gym import train

    before = copy.deepcopy(train.ALGORITHMS)
    train.train("sac", 5.0, tmp_path / "sac", max_decisions=16, eval_every=16, eval_episodes=1, final_episodes=1)
    assert before == train.ALGORITHMS
    train.train("td3", 5.0, tmp_path / "td3", max_decisions=16, eval_every=16, eval_episodes=1, final_episodes=1)


@pytest.mark.rl
def test_a_short_recipe_run_writes_a_consistent_result_and_its_model_scores_the_same(tmp_path):
    """Two PPO rollouts of 2 048 decisions through ``maglev.gym.train``: the result's fields agree with each other
    (decisions over the training's seconds, the score from its own baselines, the documented
    seeds), the model kept is the best checkpoint on the validation episodes (none of them
    scored), and the saved model, loaded back, scores what the result says."""
    _sb3()
    from maglev.gym import train
    from maglev.gym.benchmark import EPISODE_SEEDS, VALIDATION_SEEDS, benchmark

    assert not set(VALIDATION_SEEDS) & set(EPISODE_SEEDS)
    out = tmp_path / "ppo"
    result = train.train("ppo", 5.0, out, max_decisions=4096, eval_every=2048, eval_episodes=1, final_episodes=2)
    curve = np.genfromtxt(out / "curve.csv", delimiter=",", names=True)
    checkpoints = curve[curve["validation"] == 1]
    assert len(checkpoints) == 3 and curve["validation"][-1] == 0  # 2 048, 4 096, the last; then the benchmark
    assert result["kept_validation_score"] == pytest.approx(checkpoints["score"].max(), rel=1e-8)  # the CSV's digits
    assert result["kept_decisions"] == checkpoints["decisions"][checkpoints["score"].argmax()] == curve["decisions"][-1]
    assert sorted(p.name for p in out.iterdir()) == ["curve.csv", "learning_curve.png", "model.zip", "result.json"]
    assert json.loads((out / "result.json").read_text()) == json.loads(json.dumps(result))
    assert result["decisions"] >= 2048 and result["decisions_per_s"] == pytest.approx(
        result["decisions"] / result["train_wall_s"]
    )
    bench = result["benchmark"]
    assert [e["seed"] for e in bench["per_episode"]] == list(EPISODE_SEEDS[:2])
    base = bench["baselines"]
    normalised = (result["return_per_step"] - base["random"]) / (base["lqr"] - base["random"])
    assert result["score"] == pytest.approx(normalised)
    assert result["hyperparameters"]["gamma"] == pytest.approx(0.99**0.25)  # 0.99 per 4 ms at 1 kHz
    policy = train.load(out)
    again = benchmark(policy, episodes=2)
    assert again.score == result["score"] and again.policy == "PPO"
    assert benchmark(policy, episodes=1, validation=True).score == result["kept_validation_score"]
    # and it trained: the saved weights are not those the same seed starts from
    import torch
    from stable_baselines3 import PPO

    from maglev.gym import sb3_vec_env

    kwargs = train.ALGORITHMS["ppo"].kwargs["policy_kwargs"]
    fresh = PPO("MlpPolicy", sb3_vec_env(2, **train.TRAIN_FIELDS), seed=0, policy_kwargs=kwargs, device="cpu")
    trained = dict(policy.model.policy.named_parameters())
    assert any(not torch.equal(p, trained[name]) for name, p in fresh.policy.named_parameters() if name in trained)


def test_the_recipes_bad_options_are_one_line_and_exit_2(tmp_path, capsys):
    from maglev.gym import train

    (tmp_path / "file").write_text("x")
    for argv in (
        ["--algo", "dqn", "--minutes", "1", "--out", str(tmp_path / "a")],
        ["--algo", "ppo", "--minutes", "0", "--out", str(tmp_path / "a")],
        ["--algo", "ppo", "--minutes", "1", "--out", str(tmp_path / "file" / "a")],
        ["--algo", "ppo", "--minutes", "soon", "--out", str(tmp_path / "a")],
        ["--algo", "ppo", "--minutes", "1"],
    ):
        try:
            code = train.main(argv)
        except SystemExit as exit_:  # argparse's own refusals
            code = exit_.code
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and "error" in err, (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # nothing written


def test_the_sensors_gain_and_offset_are_drawn_and_read_as_the_rig_would():
    """K_s within ±f_s of 2.83 mm/V read at 2.83 mm/V, and x_o within ±o: at rest the sensor
    reads T_b − (K_r/K_s)·(T_b − x_b − x_o), to half an ADC count (no noise)."""
    env = _env(noise_std_mm=0.0, randomization={"sensor_gain_fraction": 0.1, "sensor_offset_mm": 0.5})
    gains, offsets = set(), set()
    for seed in range(6):
        _, info = env.reset(seed=seed)
        k_s, x_o = info["sensor"]["sensitivity_m_per_V"], info["sensor"]["offset_m"]
        assert abs(k_s / 2.83e-3 - 1) <= 0.1 + 1e-12 and abs(x_o) <= 0.5e-3
        y = env.unwrapped.measurement[0]
        expected = P.travel_m - 2.83e-3 / k_s * (P.travel_m - info["gap_m"] - x_o)
        assert abs(y - expected) <= 2.83e-3 * 20 / 4096 / 2 + 1e-12  # K_r·q/2
        gains.add(k_s)
        offsets.add(x_o)
    assert len(gains) == len(offsets) == 6


def test_the_episodes_plant_is_the_rung_of_the_ladder_its_options_name():
    """``EnvOptions.plant``: a levitating start holds I = I_c0 of the true plant, which under
    F = K_m·I²/(2(x + x₀)²) is (x + x₀)·√(2Mg/K_m), (x + x₀)/x times the ideal plant's; the
    sensor's quadratic term c reads the ball at x − c·u² (u = T_b − x, the distance from the
    post); a randomised episode keeps the term; options that differ only in ``plant`` hash alike;
    a drifting coil (R_c + Ṙ_c·t, the model's clock) is not batched, and its members are the
    single environment's through autoresets; a name off the ladder, or a value a run refuses, is
    one error naming it."""
    from maglev.gym.env import LevitationEnv
    from maglev.gym.options import EnvOptions
    from maglev.gym.vector import BATCHED_FROM, LevitationVectorEnv
    from maglev.twin.sensor import SensorParams

    fixed = {"setpoint_mm": 9.0, "initial_offset_mm": 0.0, "noise_std_mm": 0.0, "observation": "legacy"}
    offset_mm, c_per_mm = 0.3, 0.004
    ideal, rung = (
        LevitationEnv(**fixed),
        LevitationEnv(**fixed, plant={"force_gap_offset_mm": offset_mm, "sensor_quadratic_per_mm": c_per_mm}),
    )
    (y_ideal, *_), info_ideal = ideal.reset(seed=0)
    (y_rung, *_), info_rung = rung.reset(seed=0)
    assert info_rung["gap_m"] == info_ideal["gap_m"] == pytest.approx(9e-3)
    assert info_rung["current_A"] / info_ideal["current_A"] == pytest.approx((9.0 + offset_mm) / 9.0, rel=1e-9)
    u_mm = rung.plant.params.travel_m * 1e3 - 9.0
    lsb_m = SensorParams().lsb_V * SensorParams().readout_m_per_V
    assert abs((y_rung - y_ideal) - (-c_per_mm * u_mm**2 * 1e-3)) <= 1.5 * lsb_m
    drawn = LevitationEnv(plant={"force_gap_offset_mm": offset_mm}, randomization={"km_fraction": 0.05})
    drawn.reset(seed=1)
    assert drawn.plant.params.force_gap_offset_m == pytest.approx(offset_mm * 1e-3)
    assert drawn.plant.params.km != ideal.plant.params.km
    assert hash(rung.options) == hash(EnvOptions(**fixed, plant={"force_gap_offset_mm": 0.0}))  # by the others
    # a drift reads the model's clock, which a batch's members share: one after the other, as singles
    drifting = {"plant": {"coil_resistance_drift_ohm_per_s": 0.01}, "episode_s": 0.1}
    vector = LevitationVectorEnv(num_envs=BATCHED_FROM, **drifting)
    assert not vector.batched
    with pytest.raises(ValueError, match="coil-resistance drift"):
        LevitationVectorEnv(num_envs=BATCHED_FROM, batched=True, **drifting)
    single = LevitationEnv(**drifting)
    obs, _ = vector.reset(seed=3)
    single_obs, _ = single.reset(seed=3)
    for _ in range(2 * single.options.episode_steps + 1):  # through two autoresets
        obs, *_ = vector.step(np.zeros((BATCHED_FROM, 1)))
        single_obs, _, terminated, truncated, _ = single.step(np.zeros(1))
        if terminated or truncated:
            np.testing.assert_array_equal(obs[0], single_obs)
            single_obs, _ = single.reset()
            obs, *_ = vector.step(np.zeros((BATCHED_FROM, 1)))
        np.testing.assert_array_equal(obs[0], single_obs)
    with pytest.raises(ValueError, match=r"^plant\['km'\]: not a term of the plant's ladder"):
        LevitationEnv(plant={"km": 7e-5})
    with pytest.raises(ValueError, match=r"^plant\['force_exponent'\]=100\.0: must be"):
        LevitationEnv(plant={"force_exponent": 100.0})
    with pytest.raises(ValueError, match=r"^plant\['force_gap_offset_mm'\]='a': must be a number"):
        LevitationEnv(plant={"force_gap_offset_mm": "a"})
