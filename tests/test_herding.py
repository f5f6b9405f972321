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
