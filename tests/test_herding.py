"""Stalled steps, the dog's way out of corners, the geodesic input and the shipped maps."""

from __future__ import annotations

import dataclasses

import numpy as np

from policies import constant
from shepherd2d.metrics import STALLED_EPISODE_STEPS
from shepherd2d.runner import run_world
from shepherd2d.scenario import debie2021
from shepherd2d.world import World


def quiet_model(**changes):
    return dataclasses.replace(debie2021().model, e=0.0, p_graze=0.0, **changes)


def _grid_flock(n: int, x0: float, y0: float, spacing: float = 3.0) -> np.ndarray:
    side = int(np.ceil(np.sqrt(n)))
    return np.array([[x0 + spacing * (i % side), y0 + spacing * (i // side)] for i in range(n)])


def test_a_resting_dog_beside_a_still_flock_stalls_every_step():
    scenario = debie2021().replace(n_sheep=9, model=quiet_model(), max_steps=150)
    world = World(scenario, [0])
    # Sheep 3 m apart (beyond r_a): nothing moves them while the dog rests beyond r_s.
    world.set_state(0, sheep=_grid_flock(9, 300.0, 300.0), dogs=np.array([[100.0, 100.0]]))
    run_world(world, constant("rest"))
    (m,) = world.metrics()
    assert m.stalled_steps == m.steps == 150
    assert m.stalled and m.stalled_steps > STALLED_EPISODE_STEPS


def test_a_moving_episode_has_no_stalled_steps():
    scenario = debie2021().replace(n_sheep=9, model=quiet_model(), max_steps=150)
    world = World(scenario, [0])
    world.set_state(0, sheep=_grid_flock(9, 300.0, 300.0), dogs=np.array([[360.0, 360.0]]))
    run_world(world, constant("drive"))
    (m,) = world.metrics()
    assert m.drive == 150 and m.stalled_steps == 0 and not m.stalled


def test_stalled_steps_reach_the_json_and_the_results_columns():
    from evolve.sweep import RESULT_COLUMNS

    world = World(debie2021().replace(max_steps=5), [0])
    run_world(world, constant("rest"))
    assert "stalled_steps" in world.metrics()[0].to_dict()
    assert "stalled_steps" in RESULT_COLUMNS


def test_flock_pinned_in_the_far_corner_is_brought_out():
    """strombom2014 seed 103 used to end with the flock pinned in the corner (150, 150)
    and the dog frozen beside it: the driving point lay outside the paddock."""
    from policies import StrombomPolicy
    from shepherd2d.scenario import strombom2014

    world = World(strombom2014(), [103, 105])
    run_world(world, StrombomPolicy())
    for m in world.metrics():
        assert m.success and not m.stalled


def test_flank_point_replaces_a_driving_point_beyond_the_corner():
    from shepherd2d.observation import DRIVE

    scenario = debie2021().replace(n_sheep=9, model=quiet_model(r_s=1.0), max_steps=10)
    world = World(scenario, [0])
    flock = _grid_flock(9, 493.0, 493.0)  # GCM (496, 496): the point lies beyond
    world.set_state(0, sheep=flock, dogs=np.array([[470.0, 470.0]]))
    world.step(np.array([[DRIVE]]))
    target = world.target[0, 0]
    size, r = scenario.paddock_size, scenario.model.dog_radius
    assert np.all(target >= r) and np.all(target <= size - r)
    # Not the clamped corner: a flank point along one of the two walls, off the diagonal.
    assert abs(target[0] - target[1]) > 5.0
