"""pickle and copy.deepcopy of the vector and PettingZoo envs: an exact, independent copy
that steps on as the original does, through a world snapshot or, where snapshots cannot
run, by replaying the env's calls since its last reset."""

from __future__ import annotations

import copy
import os
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from support import ROOT

import shepherd2d
from shepherd2d import snapshot
from shepherd2d.obstacles import CircleObstacle


def vector(mode: str = "next_step") -> gym.vector.VectorEnv:
    return gym.make_vec(
        "Shepherd2D-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        noise=0.5,
        max_steps=40,
        autoreset_mode=gym.vector.AutoresetMode[mode.upper()],
    )


def same_future_vector(env, other, steps: int = 50, seed: int = 0) -> bool:
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        actions = rng.integers(0, 3, 3)
        a, b = env.step(actions), other.step(actions)
        if not all(np.array_equal(x, y) for x, y in zip(a[:4], b[:4], strict=True)):
            return False
    return True


def same_future_parallel(env, other, steps: int = 40, seed: int = 0) -> bool:
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        if not env.agents:
            return not other.agents
        actions = {agent: int(rng.integers(0, 3)) for agent in env.agents}
        a, b = env.step(actions), other.step(dict(actions))
        for x, y in zip(a[:4], b[:4], strict=True):
            if x.keys() != y.keys() or not all(np.array_equal(x[k], y[k]) for k in x):
                return False
    return True


@pytest.mark.parametrize("replay", [False, True])
@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_a_vector_env_copies_exactly(monkeypatch, replay, mode):
    if replay:
        monkeypatch.setattr(snapshot, "snapshot_support", lambda: (False, "off for the test"))
    env = vector(mode)
    env.reset(seed=4)
    rng = np.random.default_rng(1)
    for _ in range(55):  # past an episode's end: restarts happened
        env.step(rng.integers(0, 3, 3))
    pickled = pickle.loads(pickle.dumps(env))
    deep = copy.deepcopy(env)
    twin = copy.deepcopy(env)
    assert same_future_vector(env, pickled)
    assert same_future_vector(twin, deep)


@pytest.mark.parametrize("replay", [False, True])
def test_a_pettingzoo_env_copies_exactly(monkeypatch, replay):
    if replay:
        monkeypatch.setattr(snapshot, "snapshot_support", lambda: (False, "off for the test"))
    env = shepherd2d.parallel_env(n_dogs=2, n_sheep=20, max_steps=120, noise=0.4)
    env.reset(seed=7)
    for _ in range(25):
        env.step({agent: 1 for agent in env.agents})
    twin = copy.deepcopy(env)
    assert same_future_parallel(env, pickle.loads(pickle.dumps(twin)))


def test_copies_before_the_first_reset_and_independence():
    env = vector()
    fresh = pickle.loads(pickle.dumps(env))
    assert fresh.world is None
    env.reset(seed=2)
    copied = copy.deepcopy(env)
    copied.step(np.zeros(3, dtype=np.int64))
    assert copied.world.t == 1 and env.world.t == 0  # nothing shared


def test_a_replayed_copy_refuses_a_world_changed_outside_step(monkeypatch):
    monkeypatch.setattr(snapshot, "snapshot_support", lambda: (False, "off for the test"))
    env = vector()
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.int64))
    env.unwrapped.world.add_obstacle(CircleObstacle(center=(300.0, 300.0), radius=10.0))
    data = pickle.dumps(env)
    with pytest.raises(RuntimeError, match="did not reproduce the pickled world"):
        pickle.loads(data)


@pytest.mark.slow  # 1.3-1.9 s: make test-fast stays under 2 minutes (CI runs every test)
def test_without_numba_s_jit_every_env_pickles_by_replay():
    code = """
import pickle, numpy as np, gymnasium as gym, shepherd2d
from shepherd2d import ShepherdEnv
single = ShepherdEnv(n_sheep=4, max_steps=30)
single.reset(seed=1)
single.step(0)
copy = pickle.loads(pickle.dumps(single))
assert np.array_equal(copy.step(1)[0], single.step(1)[0])
vec = gym.make_vec("Shepherd2D-v0", num_envs=2, vectorization_mode="vector_entry_point",
                   n_sheep=4, max_steps=30)
vec.reset(seed=1)
vec.step(np.array([0, 2]))
twin = pickle.loads(pickle.dumps(vec))
assert np.array_equal(twin.step(np.array([1, 1]))[0], vec.step(np.array([1, 1]))[0])
print("ok")
"""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "ok"
