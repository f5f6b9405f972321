"""``observation="flock"``: ``flock_features`` as each env's observation.

Its space (``Box(-1, 1, (9 + 2 FLOCK_SHEEP + 2 (M - 1),))``), that each env shows exactly
``flock_features`` (the PettingZoo agent j its row j), and the features computed by hand
on a flock placed by hand with :meth:`World.set_state`: one sheep at a known offset in the
frame aligned with where the flock heads.
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from shepherd2d import ShepherdEnv, ShepherdParallelEnv, ShepherdVectorEnv
from shepherd2d.observation import (
    FLOCK_SHEEP,
    Decision,
    flock_feature_names,
    flock_features,
    furthest_sheep,
)
from shepherd2d.world import World


def test_the_space_has_a_column_per_feature_name():
    assert FLOCK_SHEEP == 5
    for m in (1, 2, 4):
        names = flock_feature_names(m)
        assert len(names) == 9 + 2 * FLOCK_SHEEP + 2 * (m - 1)
        box = spaces.Box(-1.0, 1.0, (len(names),), np.float32)
        assert ShepherdParallelEnv(m, observation="flock").observation_space("dog_0") == box
    box = spaces.Box(-1.0, 1.0, (19,), np.float32)
    assert ShepherdEnv(observation="flock").observation_space == box
    vec = ShepherdVectorEnv(3, observation="flock")
    assert vec.single_observation_space == box
    assert vec.observation_space == spaces.Box(-1.0, 1.0, (3, 19), np.float32)


def test_the_single_and_vector_envs_show_flock_features():
    env = ShepherdEnv(observation="flock", perception_noise=0.5, n_sheep=8, max_steps=60)
    vec = ShepherdVectorEnv(2, observation="flock", perception_noise=0.5, n_sheep=8, max_steps=60)
    obs, _ = env.reset(seed=3)
    vobs, _ = vec.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(40):
        want = flock_features(env.world.observe())[0, 0].astype(np.float32)
        assert obs.dtype == np.float32 and np.array_equal(obs, want)
        assert env.observation_space.contains(obs)
        assert np.array_equal(vobs, flock_features(vec.world.observe())[:, 0].astype(np.float32))
        assert vec.observation_space.contains(vobs)
        obs, *_ = env.step(int(rng.integers(0, 3)))
        vobs, *_ = vec.step(rng.integers(0, 3, 2))
    assert np.abs(obs).max() > 0  # a picture, not zeros


def test_each_pettingzoo_agent_sees_its_own_row():
    env = ShepherdParallelEnv(3, observation="flock", perception_noise=0.5, max_steps=40)
    observations, _ = env.reset(seed=1)
    for _ in range(10):
        rows = flock_features(env.world.observe())[0].astype(np.float32)
        for j, agent in enumerate(env.possible_agents):
            assert np.array_equal(observations[agent], rows[j])
            assert env.observation_space(agent).contains(observations[agent])
        assert not np.array_equal(rows[0], rows[1])  # each dog in its own frame
        observations, *_ = env.step(dict.fromkeys(env.agents, 0))


def test_the_rich_observation_in_the_pettingzoo_env_is_each_dog_s_row():
    from shepherd2d.observation import rich_features

    env = ShepherdParallelEnv(2, observation="rich", perception_noise=0.3, max_steps=40)
    observations, _ = env.reset(seed=2)
    rows = rich_features(env.world.observe())[0].astype(np.float32)
    assert all(np.array_equal(observations[a], rows[j]) for j, a in enumerate(env.agents))


# ---------------------------------------------------------------------- by hand

GCM = np.array([250.0, 200.0])
GOAL = (250.0, 450.0)  # straight north of the flock: the frame's x axis is the paddock's +y
SHEEP = GCM + np.array([[30.0, 0.0], [-15.0, 2.0], [-15.0, -2.0]])  # sums to the GCM
DOGS = np.array([[250.0, 100.0], [350.0, 200.0]])


def _hand_placed(n_dogs: int) -> World:
    sc = ShepherdEnv(n_sheep=3, goal=GOAL).scenario
    world = World(sc.with_dogs(n_dogs) if n_dogs > 1 else sc, [0])
    world.set_state(0, sheep=SHEEP, dogs=DOGS[:n_dogs])
    return world


def test_the_hand_placed_flock_in_the_goal_aligned_frame():
    world = _hand_placed(1)
    seen = world.observe()
    assert seen.gcm[0, 0] == pytest.approx(GCM)
    sc = world.scenario
    diag, size, f_n = sc.diagonal, sc.paddock_size, sc.f_n
    squash = 4 * f_n
    r_far, r_near = 30.0, float(np.hypot(15.0, 2.0))
    # In the frame (x: heading north, y: its left, west), the paddock's (dx, dy) is
    # (dy, -dx): the straggler 30 m east of the GCM sits at (0, -30), to the right.
    want = [
        250.0 / diag,  # |goal - gcm| / diagonal
        -100.0 / diag,  # the dog 100 m south: behind the flock
        0.0,
        250.0 / size,  # the GCM in the paddock
        200.0 / size,
        0.0,  # the heading, north
        1.0,
        r_far / (squash + r_far),  # d_far_gcm squashed
        1.0,  # every sheep beyond f_N (4.2 m) of the GCM
        0.0,  # sheep 1: the straggler
        -r_far / (squash + r_far),
        2.0 / (squash + r_near),  # sheep 2: (-15, 2) -> (2, 15); the lower index on ties
        15.0 / (squash + r_near),
        -2.0 / (squash + r_near),  # sheep 3: (-15, -2) -> (-2, 15)
        15.0 / (squash + r_near),
    ]
    want += want[-2:] * 2  # sheep 4 and 5: the nearest repeated (the flock has 3)
    got = flock_features(seen)[0, 0]
    assert got.shape == (19,)
    assert got == pytest.approx(np.array(want), abs=1e-12)
    order = furthest_sheep(seen)[0][0, 0]
    assert order.tolist() == [0, 1, 2, 2, 2]


def test_the_other_dog_in_each_dog_s_frame():
    world = _hand_placed(2)
    rows = flock_features(world.observe())[0]
    diag = world.scenario.diagonal
    assert rows.shape == (2, 21)
    # dog 1 is 100 m east of the GCM: to the right of the heading, (0, -100) in the frame
    assert rows[0, -2:] == pytest.approx([0.0, -100.0 / diag], abs=1e-12)
    # dog 0 is 100 m south of it: behind the flock, (-100, 0)
    assert rows[1, -2:] == pytest.approx([-100.0 / diag, 0.0], abs=1e-12)
    assert rows[1, 1:3] == pytest.approx([0.0, -100.0 / diag], abs=1e-12)  # dog 1 itself


def test_turning_the_whole_picture_leaves_the_frame_s_columns():
    """The flock, the dog and the goal turned a quarter round the paddock's centre: the
    columns in the flock's frame stay, those in the paddock's (GCM, heading) turn."""
    world = _hand_placed(1)
    before = flock_features(world.observe())[0, 0]
    centre = np.array([250.0, 250.0])

    def turn(p: np.ndarray) -> np.ndarray:
        d = np.asarray(p) - centre
        return centre + np.stack([-d[..., 1], d[..., 0]], axis=-1)

    sc = ShepherdEnv(n_sheep=3, goal=tuple(turn(np.array(GOAL)))).scenario
    turned = World(sc, [0])
    turned.set_state(0, sheep=turn(SHEEP), dogs=turn(DOGS[:1]))
    after = flock_features(turned.observe())[0, 0]
    frame = [0, 1, 2, 7, 8, *range(9, 19)]
    assert after[frame] == pytest.approx(before[frame], abs=1e-12)
    assert after[5:7] == pytest.approx([-1.0, 0.0], abs=1e-12)  # heading north -> west
    assert after[3:5] == pytest.approx(turn(GCM) / sc.paddock_size, abs=1e-12)


def test_the_features_follow_the_world_through_a_step():
    world = _hand_placed(1)
    world.step(Decision(behaviour=np.array([[0]])))
    seen = world.observe()
    f = flock_features(seen)[0, 0]
    gcm = seen.gcm[0, 0]
    assert f[3:5] == pytest.approx(gcm / world.scenario.paddock_size)
    assert f[0] == pytest.approx(np.hypot(*(np.array(GOAL) - gcm)) / world.scenario.diagonal)
