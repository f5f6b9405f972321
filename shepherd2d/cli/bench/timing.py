"""What every benchmark shares: best-of timing, the env-step rate of a policy in a
scenario, and compiling the kernels before anything is timed."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ...scenario import Scenario, debie2021
from ...world import World

BATCH = 20
"""Episodes of a batched world in the arena, breakdown, obstacle and I/O measurements."""


def best_of(repeats: int, fn: Callable[[], float]) -> float:
    """The least of ``repeats`` runs of ``fn`` (a duration: the least disturbed run)."""
    return min(fn() for _ in range(repeats))


def episode_rate(
    scenario: Scenario, episodes: int, steps: int, repeats: int, policy: Any = None
) -> float:
    """Env-steps per second of ``policy`` (default Strombom) in ``scenario`` with
    ``episodes`` batched."""
    from policies import StrombomPolicy

    policy = StrombomPolicy() if policy is None else policy
    sc = scenario.replace(max_steps=steps)

    def once() -> float:
        world = World(sc, list(range(episodes)))
        start = time.perf_counter()
        while not world.done:
            world.step(policy(world.observe()))
        elapsed = time.perf_counter() - start
        return elapsed / int(world.steps.sum())

    return 1.0 / best_of(repeats, once)


def compile_kernels() -> None:
    """Two steps of a small batched world, so that no measurement pays for numba's
    compilation or cache load."""
    World(debie2021().replace(max_steps=2), [0, 1]).step(np.zeros((2, 1), dtype=np.int64))
