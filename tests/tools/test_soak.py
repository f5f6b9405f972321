"""The soak (``tools/soak.py``): a short run under hostile drops finds nothing, and its
checks do catch what they look for."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from support import ROOT, load_tool, tool_path

from shepherd2d.obstacles import CircleObstacle, PolygonObstacle
from shepherd2d.scenario import debie2021
from shepherd2d.world import World

SOAK = tool_path("soak")


def _soak_module():
    return load_tool("soak")


@pytest.mark.slow
def test_a_short_soak_finds_no_violation():
    """2 x 10^4 env-steps at noise 1.0, drops every 20-80 steps (the full 10^6 is run by
    hand: docs/MODEL.md)."""
    run = subprocess.run(
        [sys.executable, str(SOAK), "--env-steps", "20000", "--episodes", "8", "--seed", "2"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    rows = dict(line.split(None, 1) for line in run.stdout.splitlines() if line.strip())
    assert int(rows["env_steps"]) >= 20000
    assert int(rows["drops"]) >= 20  # the drops did happen, and moved bodies
    assert int(rows["bodies_moved_by_drops"]) > 0
    for key in ("nan", "outside_paddock", "centres_inside", "discs_inside", "too_far"):
        assert rows[key].strip() == "0", key
    assert rows["violations"].strip() == "0"


def test_the_soak_checks_catch_bodies_inside_obstacles_and_outside_the_walls():
    soak = _soak_module()
    world = World(debie2021().replace(n_sheep=3), [0])
    rock = CircleObstacle(center=(250.0, 250.0), radius=10.0)
    box = PolygonObstacle(points=((300.0, 300.0), (320.0, 300.0), (320.0, 320.0), (300.0, 320.0)))
    world.add_obstacle(rock)
    world.add_obstacle(box)
    solids = {id(o): soak._solid(o) for o in world.obstacles}
    counts = soak.Counts()
    soak.check_bodies(world, solids, counts, "step")
    assert counts.violations() == 0
    # what the checks read: the world's positions (put there behind its back)
    world.pos[0, 0] = (252.0, 250.0)  # a centre in the rock
    world.pos[0, 1] = (310.0, 320.3)  # a disc reaching 0.2 m into the box
    world.pos[0, 2] = (0.2, 100.0)  # beyond the walls' margin
    world.pos[0, 3] = (np.nan, 1.0)  # the dog
    soak.check_bodies(world, solids, counts, "step")
    assert (counts.centres_inside, counts.discs_inside) == (1, 1)
    assert (counts.outside_paddock, counts.nan) == (1, 1)
    assert counts.violations() == 4


@pytest.mark.slow
def test_the_soak_refuses_bad_arguments_with_exit_2():
    run = subprocess.run(
        [sys.executable, str(SOAK), "--env-steps", "0"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert run.returncode == 2
    assert "--env-steps: must lie in [1, 1e9], got 0" in run.stderr
