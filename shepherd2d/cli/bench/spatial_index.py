"""pymunk's bounding-box tree against its spatial hash on a flock of 10,000
(``bench --index``): why the simulator keeps the tree."""

from __future__ import annotations

import math
from typing import Any

from ...scenario import debie2021
from ...world import StageTimes, World


def compare_spatial_index(
    n_sheep: int = 10_000, steps: int = 10, repeats: int = 3, cells: tuple[float, ...] = (1.0, 2.0)
) -> dict[str, Any]:
    """Milliseconds of the physics stage per step of one ``for_flock(n_sheep)`` episode
    under Strombom with pymunk's default bounding-box tree and with its spatial hash of
    each cell size (``Space.use_spatial_hash``), alternately, best of ``repeats``."""
    from policies import StrombomPolicy

    policy = StrombomPolicy()
    scenario = debie2021().for_flock(n_sheep).replace(max_steps=100 * steps)
    names = ["tree", *(f"hash_{c:g}m" for c in cells)]
    best = dict.fromkeys(names, math.inf)
    for _ in range(repeats):
        for name, cell in zip(names, (None, *cells), strict=True):
            world = World(scenario, [0])
            if cell is not None:
                for space in world.spaces:
                    space.use_spatial_hash(cell, 4 * n_sheep)
            world.step(policy(world.observe()))
            times = StageTimes()
            for _ in range(steps):
                world.step(policy(world.observe()), stage_times=times)
            best[name] = min(best[name], 1e3 * times.physics / steps)
    return {"n_sheep": n_sheep, "physics_ms_per_step": best}
