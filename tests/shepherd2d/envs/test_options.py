"""The envs' RL options: reward="shaped", observation="rich", decision_interval=k.

Off by default (the paper's MDP, checked against a bare World stepped by hand), seeded
and step-by-step reproducible with each option, the same in the single and vector env,
refused by the PettingZoo env (but for ``observation`` and ``action``, which
test_actions.py and test_flock_observation.py cover), and their semantics checked by hand.
"""

from __future__ import annotations

import numpy as np
import pytest

from shepherd2d import ScenarioError, ShepherdEnv, ShepherdVectorEnv
from shepherd2d.envs.core import (
    SHAPING_SCALE,
    potentials,
    step_outcome,
    true_distances,
)
from shepherd2d.envs.parallel import ShepherdParallelEnv
from shepherd2d.observation import RICH_FEATURES, Decision, rich_features
from shepherd2d.world import World

OPTIONS = [
    {"reward": "shaped"},
    {"observation": "rich"},
    {"decision_interval": 7},
    {"reward": "shaped", "observation": "rich", "decision_interval": 5},
]
ACTIONS = np.random.default_rng(3).integers(0, 3, size=60)


def test_the_defaults_are_the_paper_mdp_stepped_by_hand():
    """Default env vs a bare World and the reward formula: the same floats, every step."""
    env = ShepherdEnv(noise=0.5, max_steps=80)
    obs, info = env.reset(seed=11)
    world = World(env.scenario, [info["seed"]])
    assert np.array_equal(obs, np.clip(world.observe().features[0, 0], 0, 1).astype(np.float32))
    last = true_distances(world)
    for a in ACTIONS:
        obs, reward, term, trunc, _ = env.step(int(a))
        world.step(Decision(behaviour=np.array([[a]])))
        last, want, te, tr = step_outcome(world, last, np.ones(1, dtype=bool))
        assert reward == float(want[0]) and term == bool(te[0]) and trunc == bool(tr[0])
        features = world.observe().features[0, 0]
        assert np.array_equal(obs, np.clip(features, 0, 1).astype(np.float32))
        if term or trunc:
            break


@pytest.mark.parametrize("options", OPTIONS, ids=str)
def test_two_envs_with_the_same_seed_agree_step_by_step(options):
    a, b = ShepherdEnv(noise=0.5, **options), ShepherdEnv(noise=0.5, **options)
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    assert np.array_equal(oa, ob)
    for action in ACTIONS[:25]:
        ra, rb = a.step(int(action)), b.step(int(action))
        assert np.array_equal(ra[0], rb[0]) and ra[1:4] == rb[1:4]
        assert ra[4]["steps"] == rb[4]["steps"]


@pytest.mark.parametrize("options", OPTIONS, ids=str)
def test_the_vector_env_is_the_single_env_with_each_option(options):
    vec = ShepherdVectorEnv(2, noise=0.3, max_steps=120, **options)
    singles = [ShepherdEnv(noise=0.3, max_steps=120, **options) for _ in range(2)]
    obs, _ = vec.reset(seed=9)
    for i, env in enumerate(singles):
        o, _ = env.reset(seed=9 + i)
        assert np.array_equal(obs[i], o)
    assert vec.single_observation_space == singles[0].observation_space
    for action in ACTIONS[:12]:
        obs, reward, term, trunc, _ = vec.step(np.array([action, 2 - action]))
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step(int(action if i == 0 else 2 - action))
            assert np.array_equal(obs[i], o) and reward[i] == r
            assert (term[i], trunc[i]) == (te, tr)


def test_decision_interval_holds_the_action_and_sums_the_rewards():
    held = ShepherdEnv(decision_interval=3, max_steps=10)
    plain = ShepherdEnv(max_steps=10)
    held.reset(seed=2)
    plain.reset(seed=2)
    for expected_steps in (3, 6, 9):
        _, reward, term, trunc, info = held.step(1)
        rewards = [plain.step(1)[1] for _ in range(3)]
        assert info["steps"] == expected_steps
        assert reward == (rewards[0] + rewards[1]) + rewards[2]  # summed in step order
        assert np.array_equal(held.world.pos, plain.world.pos)
        assert not (term or trunc)
    # the budget (10) cuts the last hold to one step, which truncates the episode
    _, reward, term, trunc, info = held.step(0)
    last = plain.step(0)
    assert info["steps"] == 10 and trunc and not term and last[3]
    assert reward == last[1]


def test_a_vector_episode_that_ends_inside_a_hold_waits_for_the_others():
    vec = ShepherdVectorEnv(2, decision_interval=4, max_steps=6, autoreset_mode="SameStep")
    vec.reset(seed=0)
    _, _, _, _, info = vec.step(np.array([0, 0]))
    assert list(info["steps"]) == [4, 4]
    _, _, _, trunc, info = vec.step(np.array([0, 0]))
    assert info["final_info"][0]["steps"] == info["final_info"][1]["steps"] == 6
    assert trunc.all()


def test_the_shaped_reward_adds_the_potential_difference():
    paper = ShepherdEnv(noise=0.2, max_steps=50)
    shaped = ShepherdEnv(noise=0.2, max_steps=50, reward="shaped")
    paper.reset(seed=4)
    shaped.reset(seed=4)
    before = potentials(shaped.world)[0]
    for a in ACTIONS[:20]:
        r_paper = paper.step(int(a))[1]
        r_shaped = shaped.step(int(a))[1]
        after = potentials(shaped.world)[0]
        assert r_shaped == pytest.approx(r_paper + (after - before), abs=1e-12)
        before = after


def test_the_potential_by_hand():
    env = ShepherdEnv(max_steps=50)
    env.reset(seed=1)
    sheep = env.world.sheep[0]
    gcm = sheep.mean(axis=0)
    far = np.linalg.norm(sheep - gcm, axis=1).max()
    route = np.linalg.norm(gcm - np.asarray(env.scenario.goal))
    want = -SHAPING_SCALE * (route + max(far - env.scenario.f_n, 0.0)) / env.scenario.diagonal
    assert potentials(env.world)[0] == pytest.approx(want, rel=1e-12)


def test_the_rich_observation_is_its_features_in_their_ranges():
    env = ShepherdEnv(observation="rich", noise=0.5)
    obs, _ = env.reset(seed=8)
    assert obs.shape == (len(RICH_FEATURES),) and env.observation_space.contains(obs)
    for a in ACTIONS[:30]:
        obs, *_ = env.step(int(a))
        seen = env.world.observe()
        assert np.array_equal(obs, rich_features(seen)[0, 0].astype(np.float32))
        assert np.array_equal(obs[:2], np.clip(seen.features[0, 0], 0, 1).astype(np.float32))
        assert env.observation_space.contains(obs)


def test_rich_features_by_hand():
    env = ShepherdEnv(observation="rich")
    env.reset(seed=0)
    seen = env.world.observe()
    f = rich_features(seen)[0, 0]
    dog, gcm, goal = seen.dogs[0, 0], seen.gcm[0, 0], seen.goal
    far = seen.perceived[0, 0, seen.furthest[0, 0]]
    u, v = dog - gcm, gcm - goal
    cos = u @ v / (np.linalg.norm(u) * np.linalg.norm(v))
    assert f[3] == pytest.approx(np.linalg.norm(u) / seen.diagonal)
    assert f[4] == pytest.approx((1 + cos) / 2)
    assert f[2] == pytest.approx(min(seen.d_far_gcm[0, 0] / (4 * seen.f_n), 1.0))
    spread = np.linalg.norm(seen.perceived[0, 0] - gcm, axis=1) > seen.f_n
    assert f[7] == pytest.approx(spread.mean())
    assert f[6] == pytest.approx(np.linalg.norm(dog - far) / seen.diagonal)


def test_state_carries_the_options():
    env = ShepherdEnv(reward="shaped", decision_interval=2)
    env.reset(seed=3)
    env.step(1)
    state = env.get_state()
    expected = [env.step(0)[:2] for _ in range(3)]
    env.set_state(state)
    again = [env.step(0)[:2] for _ in range(3)]
    for (oa, ra), (ob, rb) in zip(expected, again, strict=True):
        assert np.array_equal(oa, ob) and ra == rb
    with pytest.raises(ValueError, match="other options"):
        ShepherdEnv(reward="shaped").set_state(state)


@pytest.mark.parametrize(
    ("keyword", "value", "message"),
    [
        ("reward", "dense", "reward: expected 'paper' or 'shaped', got 'dense'"),
        ("reward", None, "reward: expected 'paper' or 'shaped', got None"),
        ("observation", 8, "observation: expected 'paper' or 'rich' or 'flock', got 8"),
        (
            "action",
            "discrete",
            "action: expected 'select' or 'parametric' or 'velocity', got 'discrete'",
        ),
        ("action", 0, "action: expected 'select' or 'parametric' or 'velocity', got 0"),
        ("decision_interval", 0, r"decision_interval: must lie in \[1, 10000000\], got 0"),
        ("decision_interval", 2.0, "decision_interval: expected an integer, got 2.0"),
        ("decision_interval", True, "decision_interval: expected an integer, got True"),
    ],
)
@pytest.mark.parametrize("cls", [ShepherdEnv, ShepherdVectorEnv])
def test_bad_option_values_are_one_clear_error(cls, keyword, value, message):
    with pytest.raises(ScenarioError, match=rf"^{cls.__name__}: {message}"):
        cls(**{keyword: value})


@pytest.mark.parametrize("keyword", ["reward", "decision_interval"])
def test_the_parallel_env_refuses_the_reward_and_interval_options(keyword):
    with pytest.raises(TypeError, match=rf"ShepherdParallelEnv: {keyword}: an option of"):
        ShepherdParallelEnv(2, **{keyword: "paper" if keyword != "decision_interval" else 2})


@pytest.mark.parametrize(("keyword", "value"), [("observation", "dense"), ("action", "steer")])
def test_the_parallel_env_checks_the_options_it_takes(keyword, value):
    with pytest.raises(ScenarioError, match=rf"^ShepherdParallelEnv: {keyword}: expected"):
        ShepherdParallelEnv(2, **{keyword: value})
