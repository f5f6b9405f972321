"""A seeded fuzz of the Gymnasium environment: random calls, documented outcomes only.

No hypothesis: a numpy generator picks among valid and invalid actions of every type,
resets with and without seeds, and pickle / deepcopy round trips.  Each call must either
succeed or raise one of the documented exceptions (TypeError / ValueError for a refused
action, ResetNeeded when no episode runs), exactly when expected; a refused action
must leave the env as it was, and a copy must carry on exactly as the original would.
"""

from __future__ import annotations

import copy
import pickle
import time

import gymnasium as gym  # noqa: F401  (before shepherd2d: registers the env)
import numpy as np
from gymnasium.error import ResetNeeded

from shepherd2d import ShepherdEnv

VALID = [0, 1, 2, np.int64(0), np.int32(1), np.uint8(2), np.array(1), np.array([2])]
INVALID = [
    -1,
    3,
    10**30,
    np.int64(-3),
    1.0,
    0.5,
    np.float32(2.0),
    "0",
    b"1",
    True,
    np.bool_(True),
    None,
    [0],
    (1,),
    {"a": 1},
    np.array([0, 1]),
    np.array([[2]]),
    np.array([1.0]),
    np.array([], dtype=np.int64),
    np.array(["1"]),
    np.array([5]),
    float("nan"),
    object(),
]
REFUSED = (TypeError, ValueError)


def state_of(env: ShepherdEnv) -> tuple:
    world = env.world
    if world is None:
        return (None,)
    return (world.t, world.pos.tobytes(), world.heading.tobytes(), world.rng.tobytes())


def test_fuzz_random_calls_give_clean_results_or_documented_errors():
    rng = np.random.default_rng(20240601)
    env = ShepherdEnv(noise=0.3, perception_noise=0.3, max_steps=40)
    running = False  # an episode is running (reset done, not ended)
    deadline = time.monotonic() + 2.0
    calls = {"step": 0, "refused": 0, "reset_needed": 0, "reset": 0, "copy": 0}
    for _ in range(3000):
        if time.monotonic() > deadline:
            break
        roll = rng.random()
        if roll < 0.04:
            seed = int(rng.integers(0, 1000)) if rng.random() < 0.7 else None
            obs, info = env.reset(seed=seed)
            assert env.observation_space.contains(obs) and isinstance(info["seed"], int)
            running, calls["reset"] = True, calls["reset"] + 1
        elif roll < 0.07:
            twin = pickle.loads(pickle.dumps(env)) if rng.random() < 0.5 else copy.deepcopy(env)
            assert state_of(twin) == state_of(env)
            if running:  # the copy goes on exactly as the original would
                action = int(rng.integers(0, 3))
                a, b = env.step(action), twin.step(action)
                assert a[0].tobytes() == b[0].tobytes() and a[1:4] == b[1:4]
                running = not (a[2] or a[3])
            env, calls["copy"] = twin, calls["copy"] + 1
        else:
            valid = rng.random() < 0.6
            pool = VALID if valid else INVALID
            action = pool[int(rng.integers(0, len(pool)))]
            before = state_of(env)
            try:
                obs, reward, terminated, truncated, info = env.step(action)
            except ResetNeeded:
                assert not running, "ResetNeeded while an episode runs"
                assert state_of(env) == before
                calls["reset_needed"] += 1
                continue
            except REFUSED as exc:
                assert not valid, f"valid action {action!r} refused: {exc}"
                assert str(exc).startswith("action: ")
                assert state_of(env) == before, "a refused action changed the env"
                calls["refused"] += 1
                continue
            assert running, "step succeeded with no episode running"
            assert valid, f"invalid action {action!r} accepted"
            assert env.observation_space.contains(obs)
            assert isinstance(reward, float) and np.isfinite(reward)
            assert isinstance(terminated, bool) and isinstance(truncated, bool)
            assert not (terminated and truncated)
            running = not (terminated or truncated)
            calls["step"] += 1
    # Every path was taken at least once (the fixed seed makes this stable).
    assert all(n > 0 for n in calls.values()), calls
