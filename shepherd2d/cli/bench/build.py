"""What a world with many obstacles costs to build: the scenario's checks and the world
(the dog planner's geometry and visibility graph, the flock's route, every episode's
space), at 10, 100 and 1,000 random non-overlapping rocks."""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from ...obstacles import CircleObstacle
from ...scenario import Scenario, debie2021
from ...world import World
from .timing import best_of

BUILD_COUNTS = (10, 100, 1000)
"""Rock counts of the build-cost measurement (``--quick``: the first two)."""
ROCK_GAP = 2.0
"""Least gap between two rocks (m): wider than a dog, so no rock field cuts a body off."""
ROUTE_CLEARANCE_FACTOR = 0.05
"""The route's clearance in the rock fields, as a fraction of f_N: 1,000 rocks leave no
corridor of 2 f_N, which validation would refuse (``[model] route_clearance_factor``)."""


def random_rocks(count: int, seed: int = 0, base: Scenario | None = None) -> Scenario:
    """``base`` (default debie2021) with ``count`` rocks of radius 2-4 m, one each in
    ``count`` random cells of a jittered grid over the paddock (none near the goal or the
    dogs' starts), at least ``ROCK_GAP`` apart, and the route's clearance lowered to
    ``ROUTE_CLEARANCE_FACTOR`` f_N."""
    base = debie2021() if base is None else base
    size, rng = base.paddock_size, np.random.default_rng(seed)
    side = math.ceil(math.sqrt(1.3 * count)) + 1
    cell = size / side
    keep_off = [np.asarray(base.goal), *map(np.asarray, base.dog_start)]
    room = base.goal_radius + 2.0 * cell
    cells = [
        (i, j)
        for j in range(side)
        for i in range(side)
        if all(math.dist(((i + 0.5) * cell, (j + 0.5) * cell), p) > room for p in keep_off)
    ]
    if len(cells) < count:
        raise ValueError(f"random_rocks: {count} rocks do not fit in a {size:g} m paddock")
    rocks = []
    for k in rng.permutation(len(cells))[:count]:
        i, j = cells[k]
        radius = float(rng.uniform(2.0, min(4.0, (cell - ROCK_GAP) / 2.0)))
        margin = radius + ROCK_GAP / 2.0
        x = (i * cell + margin) + rng.uniform() * (cell - 2.0 * margin)
        y = (j * cell + margin) + rng.uniform() * (cell - 2.0 * margin)
        rocks.append(CircleObstacle(center=(float(x), float(y)), radius=radius))
    model = dataclasses.replace(base.model, route_clearance_factor=ROUTE_CLEARANCE_FACTOR)
    return base.replace(obstacles=tuple(rocks), model=model)


def build_costs(*, quick: bool = False, repeats: int = 1) -> dict[str, Any]:
    """Per rock count: seconds to check the scenario (``Scenario.replace`` with the rocks)
    and to build a one-episode world of it; the best of ``repeats``."""
    World(random_rocks(40), [0])  # compiles the kernels of a sparse graph and the index
    World(random_rocks(10), [0])  # and of a complete graph (below 300 way-points)
    out: dict[str, Any] = {}
    for count in BUILD_COUNTS[:2] if quick else BUILD_COUNTS:
        field = random_rocks(count)

        def check(field: Scenario = field) -> float:
            start = time.perf_counter()
            debie2021().replace(obstacles=field.obstacles, model=field.model)
            return time.perf_counter() - start

        def build(field: Scenario = field) -> float:
            start = time.perf_counter()
            World(field, [0])
            return time.perf_counter() - start

        out[str(count)] = {
            "validate_s": best_of(repeats, check),
            "world_s": best_of(repeats, build),
        }
    return out
