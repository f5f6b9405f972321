"""What a policy hands the world is checked before any compiled kernel reads it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from policies import StrombomPolicy
from shepherd2d.observation import COLLECT, DRIVE, Decision
from shepherd2d.scenario import debie2021
from shepherd2d.world import World


def _world(episodes: int = 2) -> World:
    return World(debie2021().replace(max_steps=50), list(range(episodes)))


@pytest.mark.parametrize("index", [20, 999, 10**8, -1])
def test_collect_index_outside_the_flock_is_refused(index):
    world = _world()
    collect = np.zeros((2, 1), dtype=np.int64)
    collect[1, 0] = index
    with pytest.raises(ValueError, match=rf"collect_index: {index} for episode 1, dog 0"):
        world.step(Decision(behaviour=np.full((2, 1), COLLECT), collect_index=collect))
    assert world.t == 0  # nothing moved


def test_a_huge_collect_index_does_not_crash_the_interpreter():
    code = (
        "import numpy as np\n"
        "from shepherd2d.observation import Decision\n"
        "from shepherd2d.scenario import debie2021\n"
        "from shepherd2d.world import World\n"
        "w = World(debie2021(), [0])\n"
        "try:\n"
        "    w.step(Decision(behaviour=np.ones((1, 1), dtype=np.int64),"
        " collect_index=np.full((1, 1), 10**8)))\n"
        "except ValueError as exc:\n"
        "    print('refused:', exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("refused: collect_index")


@pytest.mark.parametrize(
    "behaviour, message",
    [
        (np.array([[1.7], [0.0]]), "expected integers"),
        (np.array([["1"], ["0"]]), "expected integers"),
        (np.array([[3], [0]]), "behaviour: 3 for episode 0, dog 0"),
        (np.zeros((2, 2), dtype=np.int64), "expected shape"),
    ],
)
def test_bad_behaviour_codes_are_refused(behaviour, message):
    with pytest.raises(ValueError, match=message):
        _world().step(Decision(behaviour=behaviour))


def test_indices_of_finished_episodes_are_not_read():
    world = _world()
    world.active[1] = False
    collect = np.array([[0], [10**8]])
    world.step(Decision(behaviour=np.full((2, 1), DRIVE), collect_index=collect))
    assert world.t == 1


def test_observations_are_read_only_and_do_not_change_later():
    world = _world()
    obs = world.observe()
    for name in ("perceived", "gcm", "furthest", "d_gcm_goal", "d_far_gcm", "dogs", "active"):
        array = getattr(obs, name)
        with pytest.raises(ValueError, match="read-only"):
            array[...] = 0
    kept = obs.dogs.copy(), obs.gcm.copy()
    policy = StrombomPolicy()
    for _ in range(5):
        world.step(policy(world.observe()))
    assert np.array_equal(obs.dogs, kept[0]) and np.array_equal(obs.gcm, kept[1])
    assert not np.array_equal(world.dogs, kept[0])


def test_a_policy_writing_into_its_observation_cannot_move_the_dog():
    class Meddler:
        name = "meddler"

        def __call__(self, obs):
            try:
                obs.dogs[:] = 250.0
            except ValueError:
                pass
            return StrombomPolicy()(obs)

    meddled, clean = _world(1), _world(1)
    for _ in range(20):
        meddled.step(Meddler()(meddled.observe()))
        clean.step(StrombomPolicy()(clean.observe()))
    assert np.array_equal(meddled.pos, clean.pos)
    assert meddled.metrics() == clean.metrics()
