"""The cost per step of one episode as the flock grows (the paddock grown with it)."""

from __future__ import annotations

import time
from typing import Any

from ...scenario import debie2021
from ...world import World

SCALING_SIZES = (20, 50, 150, 500, 2000, 5000, 10_000)
"""Flock sizes of the scaling measurement (one episode, the paddock grown with N)."""


def scaling(sizes: tuple[int, ...], steps: int) -> dict[str, Any]:
    """Cost per step of one episode (Strombom) for each flock size, and per sheep-step."""
    from policies import StrombomPolicy

    policy = StrombomPolicy()
    out: dict[str, Any] = {}
    for n in sizes:
        world = World(debie2021().for_flock(n).replace(max_steps=10 * steps + 10), [0])
        world.step(policy(world.observe()))
        n_steps = max(5, steps * 20 // max(n, 20))
        start = time.perf_counter()
        for _ in range(n_steps):
            world.step(policy(world.observe()))
        ms = 1e3 * (time.perf_counter() - start) / n_steps
        out[str(n)] = {
            "paddock_m": world.scenario.paddock_size,
            "ms_per_step": ms,
            "us_per_sheep_step": 1e3 * ms / n,
        }
    return out


def scaling_ratio(rows: dict[str, Any]) -> float:
    """Cost per sheep-step at N = 10,000 as a multiple of N = 500's (1: linear in N)."""
    return rows["10000"]["us_per_sheep_step"] / rows["500"]["us_per_sheep_step"]
