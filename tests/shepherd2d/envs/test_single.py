"""The Gymnasium environment."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import shepherd2d  # noqa: F401  (registers Shepherd2D-v0)
from shepherd2d import CircleObstacle, ModelParams, Scenario, ScenarioError, ShepherdEnv
from shepherd2d.scenario import debie2021


def true_distance(env: ShepherdEnv) -> float:
    """GCM -> goal from the true sheep positions (what the reward is computed from)."""
    gcm = env.world.sheep[0].mean(axis=0)
    return float(np.linalg.norm(gcm - np.asarray(env.scenario.goal)))


def test_registered_and_passes_check_env():
    env = gym.make("Shepherd2D-v0")
    assert isinstance(env.unwrapped, ShepherdEnv)
    check_env(env.unwrapped)
    assert env.observation_space.shape == (2,) and env.action_space.n == 3


def test_two_envs_with_the_same_seed_agree_step_by_step():
    a, b = ShepherdEnv(noise=0.5), ShepherdEnv(noise=0.5)
    oa, _ = a.reset(seed=42)
    ob, _ = b.reset(seed=42)
    assert np.array_equal(oa, ob)
    actions = np.random.default_rng(0).integers(0, 3, size=150)
    for action in actions:
        ra, rb = a.step(action), b.step(action)
        assert np.array_equal(ra[0], rb[0]) and ra[1:4] == rb[1:4]
    oc, _ = ShepherdEnv(noise=0.5).reset(seed=43)
    assert not np.array_equal(oa, oc)


def test_truncation_and_reward_sum():
    env = ShepherdEnv(debie2021(), max_steps=25)
    env.reset(seed=1)
    start = true_distance(env)
    total, steps = 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(2)
        total += reward
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == 25
    end = true_distance(env)
    assert total == pytest.approx((start - end) / env.scenario.diagonal - 1.0)
    assert info["metrics"]["rest"] == 25


def test_success_terminates_with_bonus():
    sc = debie2021().replace(spawn=((5.0, 5.0), (16.0, 16.0)))
    env = ShepherdEnv(sc)
    env.reset(seed=0)
    _, reward, terminated, truncated, _ = env.step(2)
    assert terminated and not truncated and reward > 0.99


def test_step_before_reset_is_refused():
    env = ShepherdEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    with pytest.raises(ResetNeeded):
        env.step(0)


@pytest.mark.parametrize(
    "action",
    [2, np.int64(2), np.int8(2), np.uint8(2), np.array(2), np.array([2]), np.array([2], np.uint16)],
    ids=repr,
)
def test_accepted_actions_act_like_the_int(action):
    env, ref = ShepherdEnv(), ShepherdEnv()
    env.reset(seed=4)
    ref.reset(seed=4)
    for _ in range(3):
        got, want = env.step(action), ref.step(2)
        assert np.array_equal(got[0], want[0]) and got[1:4] == want[1:4]
        assert got[4]["behaviour"] == "rest"


@pytest.mark.parametrize(
    ("action", "error"),
    [
        (1.7, TypeError),
        (1.0, TypeError),
        (np.float64(1.0), TypeError),
        ("1", TypeError),
        (True, TypeError),
        (np.bool_(False), TypeError),
        (None, TypeError),
        ([1], TypeError),
        (np.array([1.0]), TypeError),
        (np.array(True), TypeError),
        (3, ValueError),
        (-1, ValueError),
        (2**70, ValueError),
        (np.int64(5), ValueError),
        (np.array([7]), ValueError),
        (np.array([1, 2]), ValueError),
        (np.array([[1]]), ValueError),
        (np.array([], dtype=np.int64), ValueError),
    ],
    ids=repr,
)
def test_refused_actions_name_action_and_change_nothing(action, error):
    env = ShepherdEnv(perception_noise=0.5)
    obs, _ = env.reset(seed=2)
    pos, t = env.world.pos.copy(), env.world.t
    with pytest.raises(error, match=r"^action: .*got "):
        env.step(action)
    assert env.world.t == t and np.array_equal(env.world.pos, pos)
    assert np.array_equal(env._obs(), obs)
    # And the env goes on as if the refused action never came.
    ref = ShepherdEnv(perception_noise=0.5)
    ref.reset(seed=2)
    got, want = env.step(1), ref.step(1)
    assert np.array_equal(got[0], want[0]) and got[1:4] == want[1:4]


def test_step_after_the_episode_ended_needs_a_reset():
    env = ShepherdEnv(max_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        *_, truncated, _ = env.step(0)
    assert truncated
    with pytest.raises(ResetNeeded, match="ended"):
        env.step(0)
    with pytest.raises(RuntimeError):
        env.step(0)
    env.reset(seed=0)
    env.step(0)  # a reset makes it usable again

    sc = debie2021().replace(spawn=((5.0, 5.0), (16.0, 16.0)))
    env = ShepherdEnv(sc)
    env.reset(seed=0)
    assert env.step(2)[2]  # terminated
    with pytest.raises(ResetNeeded):
        env.step(2)


def test_reward_comes_from_the_true_state_under_perception_noise():
    env = ShepherdEnv(perception_noise=0.5, max_steps=150)
    obs, _ = env.reset(seed=3)
    diagonal, start = env.scenario.diagonal, true_distance(env)
    assert obs[0] != pytest.approx(start / diagonal, abs=1e-6)  # the observation stays noisy
    actions = np.random.default_rng(1).integers(0, 3, size=150)
    total, previous, steps = 0.0, start, 0
    for action in actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        now = true_distance(env)
        # Every step, not only the sum: the reward is the true progress minus the time cost.
        expected = (previous - now) / diagonal - 1.0 / 150 + (1.0 if terminated else 0.0)
        assert reward == pytest.approx(expected, abs=1e-12)
        total, previous, steps = total + reward, now, steps + 1
        if terminated or truncated:
            break
    bonus = 1.0 if terminated else 0.0
    assert total == pytest.approx((start - previous) / diagonal - steps / 150 + bonus, abs=1e-9)


def test_reward_under_noise_matches_the_noise_free_formula_for_a_still_flock():
    """With the dog resting in its corner the flock only grazes; whatever the perception
    noise, the reward is the true-distance formula, so its spread is the flock's, not
    the noise's (with the perceived distance it was ~68 times larger)."""
    rewards = {}
    for level in (0.0, 0.5):
        env = ShepherdEnv(perception_noise=level, max_steps=100)
        env.reset(seed=7)
        rewards[level] = np.array([env.step(2)[1] for _ in range(100)])
    for level, r in rewards.items():
        assert np.std(r) < 1e-3, level
    assert np.std(rewards[0.5]) < 5 * np.std(rewards[0.0]) + 1e-9


def run(env: ShepherdEnv, actions: np.ndarray) -> list[tuple]:
    """Step results as comparable tuples (observation bytes, reward, flags)."""
    out = []
    for action in actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        out.append((obs.tobytes(), reward, terminated, truncated))
        if terminated or truncated:
            break
    return out


def test_deepcopy_and_pickle_are_exact_and_independent():
    env = ShepherdEnv(noise=0.5, perception_noise=0.3)
    env.reset(seed=11)
    rng = np.random.default_rng(5)
    run(env, rng.integers(0, 3, size=300))
    assert env.world.t == 300
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    for twin in copies:
        assert twin.world is not env.world and twin.world.t == 300
        assert np.array_equal(twin.world.pos, env.world.pos)
        assert np.array_equal(twin.world.heading, env.world.heading)
    # Stepping a copy leaves the original where it was.
    pos = env.world.pos.copy()
    run(copies[0], np.zeros(5, dtype=np.int64))
    assert np.array_equal(env.world.pos, pos) and env.world.t == 300
    copies[0] = copy.deepcopy(env)
    later = rng.integers(0, 3, size=200)
    want = run(env, later)
    assert len(want) == 200
    for twin in copies:
        assert run(twin, later) == want  # bit for bit, contact caches and streams included
        assert np.array_equal(twin.world.pos, env.world.pos)


def test_pickle_carries_np_random_and_works_before_reset():
    fresh = pickle.loads(pickle.dumps(ShepherdEnv(max_steps=50)))
    assert fresh.world is None and fresh.scenario.max_steps == 50
    with pytest.raises(ResetNeeded):
        fresh.step(0)
    obs, _ = fresh.reset(seed=9)
    assert np.array_equal(obs, ShepherdEnv(max_steps=50).reset(seed=9)[0])
    # A reset without a seed continues the env's generator, in the copy as in the original.
    env = ShepherdEnv()
    env.reset(seed=1)
    env.step(0)
    twin = pickle.loads(pickle.dumps(env))
    a, b = env.reset(), twin.reset()
    assert a[1]["seed"] == b[1]["seed"] and np.array_equal(a[0], b[0])


def test_pickle_of_an_ended_episode_and_of_the_wrapped_env():
    env = ShepherdEnv(max_steps=4)
    env.reset(seed=0)
    run(env, np.zeros(10, dtype=np.int64))
    twin = pickle.loads(pickle.dumps(env))
    with pytest.raises(ResetNeeded):
        twin.step(0)
    assert twin.world.metrics()[0] == env.world.metrics()[0]
    wrapped = gym.make("Shepherd2D-v0", max_steps=30)
    wrapped.reset(seed=3)
    wrapped.step(1)
    twin = copy.deepcopy(wrapped)
    assert [wrapped.step(0)[1] for _ in range(5)] == [twin.step(0)[1] for _ in range(5)]


def copies_of(env: ShepherdEnv) -> list[ShepherdEnv]:
    """A deep copy, a pickle round trip, and a new env given ``env.get_state()``."""
    twin = ShepherdEnv(env.scenario)
    twin.set_state(pickle.loads(pickle.dumps(env.get_state())))
    return [copy.deepcopy(env), pickle.loads(pickle.dumps(env)), twin]


def test_copies_are_exact_after_changes_made_through_the_world():
    env = ShepherdEnv(noise=0.5, perception_noise=0.3)
    env.reset(seed=4)
    rng = np.random.default_rng(2)
    run(env, rng.integers(0, 3, size=120))
    pos = env.world.pos[0].copy()
    pos[0] += 1.0
    env.world.set_state(0, sheep=pos[: env.scenario.n_sheep])
    run(env, rng.integers(0, 3, size=40))
    env.world.add_obstacle(CircleObstacle(center=(420.0, 420.0), radius=12.0))
    env.world.set_noise(actuation=0.8)
    run(env, rng.integers(0, 3, size=40))
    copies = copies_of(env)
    later = rng.integers(0, 3, size=300)
    want = run(env, later)
    for twin in copies:
        assert twin.world.obstacles == env.world.obstacles
        assert run(twin, later) == want
        assert np.array_equal(twin.world.pos, env.world.pos)
        assert twin.world.metrics() == env.world.metrics()


def test_set_state_rewinds_the_env_and_its_generator():
    env = ShepherdEnv(max_steps=300)
    env.reset(seed=7)
    run(env, np.ones(50, dtype=np.int64))
    state = env.get_state()
    assert state.steps == 50 and state.episode_seed == env.get_state().episode_seed
    actions = np.random.default_rng(3).integers(0, 3, size=400)
    first = run(env, actions)  # to the end of the episode
    assert env.step.__self__ is env
    after = env.reset()
    env.set_state(state)
    assert env.world.t == 50
    assert run(env, actions) == first
    assert env.reset()[1]["seed"] == after[1]["seed"]  # np_random came back too
    before_reset = ShepherdEnv()
    before_reset.set_state(ShepherdEnv().get_state())
    assert before_reset.world is None


def test_set_state_refuses_another_scenario_or_object():
    env = ShepherdEnv()
    env.reset(seed=0)
    with pytest.raises(TypeError, match="EnvState"):
        env.set_state({"world": None})
    with pytest.raises(ValueError, match="another scenario"):
        env.set_state(ShepherdEnv(n_sheep=10).get_state())
    assert env.world.t == 0


def test_without_snapshots_copies_replay_and_refuse_a_changed_world(monkeypatch):
    import shepherd2d.envs.single as single

    monkeypatch.setattr(single, "snapshot_support", lambda: (False, "not verified"))
    env = ShepherdEnv()
    env.reset(seed=0)
    run(env, np.zeros(20, dtype=np.int64))
    twin = copy.deepcopy(env)
    assert np.array_equal(twin.world.pos, env.world.pos)
    pos = env.world.pos[0].copy()
    pos[0] += 1.0
    env.world.set_state(0, sheep=pos[: env.scenario.n_sheep])
    with pytest.raises(RuntimeError, match="replaying"):
        copy.deepcopy(env)


def test_deepcopy_after_rendering_makes_its_own_renderer():
    env = ShepherdEnv(render_mode="rgb_array", render_size=(96, 96))
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    twin = copy.deepcopy(env)
    assert twin._renderer is None and env._renderer is not None
    assert twin.render().shape == frame.shape
    twin.close()
    env.close()


def test_scenario_fields_as_keyword_arguments():
    env = gym.make("Shepherd2D-v0", n_sheep=30, goal_radius=40.0, max_steps=77)
    sc = env.unwrapped.scenario
    assert (sc.n_sheep, sc.goal_radius, sc.max_steps) == (30, 40.0, 77)
    env.reset(seed=0)
    assert env.unwrapped.world.sheep.shape == (1, 30, 2)
    model = ModelParams(r_s=50.0)
    env = ShepherdEnv(
        paddock_size=400,  # an int where a float is held: converted, not refused
        goal=[10, 10],
        spawn=np.array([[100.0, 100.0], [300.0, 300.0]]),
        dog_start=((20.0, 20.0),),
        n_dogs=1,
        actuation_noise=np.float32(0.25),
        perception_noise=0.5,
        model=model,
        obstacles=[CircleObstacle(center=(200.0, 50.0), radius=10.0)],
    )
    sc = env.scenario
    assert sc.paddock_size == 400.0 and isinstance(sc.paddock_size, float)
    assert sc.goal == (10.0, 10.0) and sc.spawn == ((100.0, 100.0), (300.0, 300.0))
    assert sc.actuation_noise == 0.25 and sc.perception_noise == 0.5 and sc.model is model
    assert len(sc.obstacles) == 1
    check_env(env, skip_render_check=True)
    # Every field but name is a keyword; passing the defaults changes nothing.
    defaults = debie2021()
    kwargs = {f.name: getattr(defaults, f.name) for f in dataclasses.fields(Scenario)}
    del kwargs["name"]
    assert ShepherdEnv(**kwargs).scenario == defaults
    # The old keywords still work; None keeps the scenario's value.
    sc = ShepherdEnv(noise=0.6, perception_noise=0.1, max_steps=None).scenario
    assert (sc.actuation_noise, sc.perception_noise, sc.max_steps) == (0.6, 0.1, 2000)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_sheep": 0}, "n_sheep"),
        ({"n_sheep": 30.0}, "n_sheep"),
        ({"n_sheep": "30"}, "n_sheep"),
        ({"n_sheep": True}, "n_sheep"),
        ({"max_steps": 0}, "max_steps"),
        ({"max_steps": 2.5}, "max_steps"),
        ({"goal_radius": -1.0}, "goal_radius"),
        ({"goal_radius": float("nan")}, "goal_radius"),
        ({"paddock_size": "big"}, "paddock_size"),
        ({"actuation_noise": 1.5}, "actuation_noise"),
        ({"noise": 1.5}, "actuation_noise"),
        ({"perception_noise": -0.1}, "perception_noise"),
        ({"goal": (1.0,)}, "goal"),
        ({"goal": (600.0, 0.0)}, "goal"),
        ({"goal": "corner"}, "goal"),
        ({"spawn": ((0.0, 0.0),)}, "spawn"),
        ({"dog_start": ((-5.0, 0.0),)}, "dog_start[0]"),
        ({"model": {"r_s": 1.0}}, "model"),
        ({"obstacles": ["rock"]}, "obstacles[0]"),
        ({"obstacles": (CircleObstacle(center=(0.0, 0.0), radius=5.0),)}, "obstacles[0]"),
        ({"paddock_size": 100.0}, "spawn"),  # the consequence is named
    ],
    ids=repr,
)
def test_bad_scenario_keywords_are_refused_by_name(kwargs, field):
    with pytest.raises(ScenarioError) as info:
        ShepherdEnv(**kwargs)
    assert info.value.field == field, str(info.value)


def test_unknown_or_conflicting_keywords():
    with pytest.raises(TypeError, match=r"n_shep.*accepted: .*n_sheep"):
        ShepherdEnv(n_shep=30)
    with pytest.raises(TypeError, match="name"):
        ShepherdEnv(name="mine")
    with pytest.raises(TypeError, match="not both"):
        ShepherdEnv(noise=0.1, actuation_noise=0.2)
    with pytest.raises(ValueError, match="one dog"):
        ShepherdEnv(n_dogs=2)
    with pytest.raises(TypeError, match="scenario"):
        ShepherdEnv(42)
