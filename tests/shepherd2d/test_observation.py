"""What a policy hands the world is checked before any compiled kernel reads it."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

from policies import StrombomPolicy
from shepherd2d.cli import main
from shepherd2d.observation import COLLECT, DRIVE, Decision
from shepherd2d.obstacles import CircleObstacle, PolygonObstacle
from shepherd2d.params import RANGES, ModelParams
from shepherd2d.scenario import ScenarioError, debie2021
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


@pytest.mark.slow  # 1.0-1.8 s: make test-fast stays under 2 minutes (CI runs every test)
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
            with contextlib.suppress(ValueError):
                obs.dogs[:] = 250.0
            return StrombomPolicy()(obs)

    meddled, clean = _world(1), _world(1)
    for _ in range(20):
        meddled.step(Meddler()(meddled.observe()))
        clean.step(StrombomPolicy()(clean.observe()))
    assert np.array_equal(meddled.pos, clean.pos)
    assert meddled.metrics() == clean.metrics()


# ---------------------------------------------------------------------- obstacles added later


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: CircleObstacle(center=(250.0, 250.0), radius=1.0), "obstacle.radius"),
        (lambda: CircleObstacle(center=(5.0, 5.0), radius=20.0), "obstacle"),  # on the goal
        (lambda: CircleObstacle(center=(900.0, 900.0), radius=20.0), "obstacle"),  # outside
        (lambda: CircleObstacle(center=(250.0, 250.0), radius=900.0), "obstacle"),  # everything
        (  # all of the goal region but a 3 m notch at the goal itself
            lambda: PolygonObstacle(
                points=((3.0, 0.0), (40.0, 0.0), (40.0, 40.0), (0.0, 40.0), (0.0, 3.0), (3.0, 3.0))
            ),
            "obstacle",
        ),
    ],
)
def test_add_obstacle_applies_the_scenario_rules(make, field):
    world = _world(1)
    before = world.pos.copy()
    with pytest.raises(ScenarioError) as info:
        world.add_obstacle(make())
    assert info.value.field == field and info.value.source == "add_obstacle"
    assert world.obstacles == [] and np.array_equal(world.pos, before)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"center": (250.0, 250.0), "radius": 0.0}, r"radius: must lie in \(0, 1e\+06\] m"),
        ({"center": (250.0, 250.0), "radius": -5.0}, r"radius: must lie in \(0, 1e\+06\] m"),
        ({"center": (250.0, 250.0), "radius": math.nan}, r"radius: must lie in \(0, 1e\+06\] m"),
        ({"center": (math.nan, 250.0), "radius": 5.0}, "center: must be finite"),
        ({"center": (250.0,), "radius": 5.0}, "center: expected a point"),
    ],
)
def test_impossible_circles_are_refused_at_construction(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CircleObstacle(**kwargs)


def test_the_same_obstacle_is_in_a_world_at_most_once():
    world = _world(1)
    rock = CircleObstacle(center=(250.0, 100.0), radius=10.0)
    world.add_obstacle(rock)
    with pytest.raises(ValueError, match="already in the world"):
        world.add_obstacle(rock)
    world.remove_obstacle(rock)
    with pytest.raises(ValueError, match="not in the world"):
        world.remove_obstacle(rock)
    twin = CircleObstacle(center=(250.0, 100.0), radius=10.0)  # equal, but another rock
    world.add_obstacle(rock)
    world.add_obstacle(twin)
    assert len(world.obstacles) == 2


# ---------------------------------------------------------------------- set_state


@pytest.mark.parametrize(
    "sheep, message",
    [
        ([[600.0, 100.0]], r"sheep\[0\].*outside the paddock"),
        ([[0.1, 100.0]], r"sheep\[0\].*outside the paddock"),
        ([[250.0, 100.0]], r"sheep\[0\].*inside an obstacle"),
        ([[math.inf, 100.0]], "finite"),
    ],
)
def test_set_state_refuses_positions_it_would_have_to_move(sheep, message):
    world = World(debie2021().replace(n_sheep=1), [0])
    world.add_obstacle(CircleObstacle(center=(250.0, 100.0), radius=10.0))
    before = world.pos.copy()
    with pytest.raises(ValueError, match=message):
        world.set_state(0, sheep=np.array(sheep), dogs=np.array([[50.0, 50.0]]))
    assert np.array_equal(world.pos, before)  # nothing placed, not even the valid dog


def test_set_state_names_a_missing_episode():
    with pytest.raises(ValueError, match=r"episode: expected 0\.\.1"):
        _world(2).set_state(5, sheep=None)


# ---------------------------------------------------------------------- model parameters


@pytest.mark.parametrize(
    "field, value",
    [
        ("max_substep_travel", 1e-9),  # would take 10^9 sub-steps a step
        ("max_substep_travel", 3.0),  # could tunnel through a 4 m obstacle
        ("sheep_radius", 300.0),
        ("sheep_radius", 1.5),  # above r_a / 2
        ("r_s", math.nan),
        ("solver_iterations", 0),
        ("n_neighbours", 1.5),
        ("graze_repulsion", 1),
        ("p_graze", 1.5),
    ],
)
def test_model_parameters_outside_their_range_are_refused(field, value):
    with pytest.raises(ValueError, match=rf"^{field}: must"):
        ModelParams(**{field: value})


def test_every_numeric_parameter_has_a_range_and_the_defaults_lie_in_it():
    numeric = {f.name for f in dataclasses.fields(ModelParams) if type(f.default) in (int, float)}
    assert numeric == set(RANGES)
    ModelParams()  # the defaults pass their own checks


def test_set_outside_a_range_is_one_line_naming_the_flag(capsys):
    code = main(["episode", "--set", "max_substep_travel=1e-9", "--max-steps", "2"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "--set" in err and "max_substep_travel: must lie in [0.05, 2]" in err


@pytest.mark.parametrize(
    "change, field",
    [
        ({"n_sheep": 30.5}, "flock.count"),
        ({"n_sheep": True}, "flock.count"),
        ({"goal": (0.0, math.nan)}, "goal.position"),
        ({"max_steps": "5"}, "episode.max_steps"),
        ({"spawn": ((0.0, 0.0),)}, "flock.spawn"),
        ({"model": 3}, "model"),
        ({"obstacles": ("rock",)}, "obstacles"),
    ],
)
def test_scenarios_built_in_python_are_type_checked(change, field):
    with pytest.raises(ScenarioError) as info:
        debie2021().replace(**change)
    assert info.value.field == field
