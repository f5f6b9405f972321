"""The batched vector env: Gymnasium's conventions, and episode for episode the single env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from policies.heuristics import StrombomPolicy
from shepherd2d import ShepherdEnv, ShepherdVectorEnv
from shepherd2d.runner import run_episodes
from shepherd2d.scenario import debie2021
from shepherd2d.world import World

K = 6


def _pair(mode: AutoresetMode, **kw):
    vec = gym.make_vec(
        "Shepherd2D-v0",
        num_envs=K,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        **kw,
    )
    sync = SyncVectorEnv([lambda: ShepherdEnv(**kw) for _ in range(K)], autoreset_mode=mode)
    return vec, sync


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_step_by_step_the_same_as_sync_vector_env(mode):
    # a short budget so every sub-env ends and restarts twice; a small flock so some succeed
    kw = {"max_steps": 45, "n_sheep": 3, "goal_radius": 200.0}
    vec, sync = _pair(mode, **kw)
    assert isinstance(vec.unwrapped, ShepherdVectorEnv)
    a, _ = vec.reset(seed=11)
    b, _ = sync.reset(seed=11)
    assert np.array_equal(a, b) and a.dtype == np.float32 and a.shape == (K, 2)
    rng = np.random.default_rng(3)
    ends = 0
    for t in range(110):
        act = rng.integers(0, 3, K)
        got, want = vec.step(act), sync.step(act)
        for x, y in zip(got[:4], want[:4], strict=True):
            assert np.array_equal(x, y), t
        ends += int((got[2] | got[3]).sum())
        if mode == AutoresetMode.SAME_STEP and (got[2] | got[3]).any():
            mask = got[4]["_final_obs"]
            assert np.array_equal(mask, want[4]["_final_obs"])
            for i in np.flatnonzero(mask):
                assert np.array_equal(got[4]["final_obs"][i], want[4]["final_obs"][i])
    assert ends >= 2 * K
    assert vec.observation_space.contains(got[0]) and vec.action_space.contains(act)


def test_ended_episodes_carry_the_single_env_metrics():
    vec = ShepherdVectorEnv(3, max_steps=30)
    single = [ShepherdEnv(max_steps=30) for _ in range(3)]
    vec.reset(seed=[4, None, 9])
    for i, env in enumerate(single):
        env.reset(seed=[4, None, 9][i] if i != 1 else 0)
    # sub-env 1 had no seed: only compare 0 and 2
    for _ in range(30):
        _, _, term, trunc, info = vec.step(np.zeros(3, dtype=np.int64))
        out = [env.step(0) for env in (single[0], single[2])]
    assert (term | trunc).all()
    assert info["_metrics"].all()
    assert info["metrics"][0] == out[0][4]["metrics"]
    assert info["metrics"][2] == out[1][4]["metrics"]


@pytest.mark.parametrize(
    ("actions", "error", "message"),
    [
        (np.zeros(K, dtype=float), TypeError, "dtype float64"),
        (np.zeros(K + 1, dtype=np.int64), ValueError, "expected shape"),
        (np.full(K, 3), ValueError, "actions[0]: 3 is not 0, 1 or 2"),
        (np.array([True] * K), TypeError, "dtype bool"),
    ],
)
def test_bad_actions_are_refused_and_change_nothing(actions, error, message):
    vec = ShepherdVectorEnv(K)
    vec.reset(seed=0)
    before = vec.world.pos.copy()
    with pytest.raises(error, match=message.replace("[", r"\[").replace("]", r"\]")):
        vec.step(actions)
    assert np.array_equal(vec.world.pos, before) and vec.world.t == 0


def test_bad_construction_and_reset():
    with pytest.raises(ValueError, match="num_envs"):
        ShepherdVectorEnv(0)
    with pytest.raises(TypeError, match="num_envs"):
        ShepherdVectorEnv(2.0)
    with pytest.raises(ValueError, match="n_dogs"):
        ShepherdVectorEnv(2, n_dogs=2)
    with pytest.raises(ValueError, match="autoreset_mode"):
        ShepherdVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED)
    vec = ShepherdVectorEnv(2)
    with pytest.raises(gym.error.ResetNeeded):
        vec.step(np.zeros(2, dtype=np.int64))
    with pytest.raises(ValueError, match="expected 2 seeds"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="options"):
        vec.reset(options={"x": 1})


def test_restarted_episode_is_a_fresh_world_with_its_seed():
    sc = debie2021().replace(max_steps=80, actuation_noise=0.5, perception_noise=0.3)
    world = World(sc, [1, 2, 3])
    policy = StrombomPolicy()
    for _ in range(25):
        world.step(policy(world.observe()))
    world.restart_episodes([1], [77])
    while not world.done:
        world.step(policy(world.observe()))
    alone, _ = run_episodes(sc, policy, [77])
    assert world.metrics()[1] == alone[0]
    with pytest.raises(ValueError, match="whole numbers"):
        world.restart_episodes([1.5], [1])
    with pytest.raises(ValueError, match="listed twice"):
        world.restart_episodes([0, 0], [1, 2])
    with pytest.raises(ValueError, match=r"expected 0\.\.2"):
        world.restart_episodes([5], [1])
    with pytest.raises(ValueError, match="seeds\\[0\\]"):
        world.restart_episodes([0], [-1])
