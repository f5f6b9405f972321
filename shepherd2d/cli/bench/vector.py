"""The batched vector env against Gymnasium's ``SyncVectorEnv``, and what a team of
dogs costs against one."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ...scenario import debie2021
from .timing import episode_rate

VECTOR_K = 64
"""Sub-environments in the vector-env comparison (the issue's case)."""


def vector_env_costs(k: int, steps: int, repeats: int) -> dict[str, Any]:
    """Microseconds per env-step of :class:`ShepherdVectorEnv` (one batched world) and of
    Gymnasium's ``SyncVectorEnv`` over K :class:`ShepherdEnv`, the same seeded actions,
    alternating runs; the best of ``repeats`` each."""
    from gymnasium.vector import SyncVectorEnv

    from ...envs.single import ShepherdEnv
    from ...envs.vector import ShepherdVectorEnv

    actions = np.random.default_rng(0).integers(0, 2, size=(steps, k))

    def timed(make: Callable[[], Any]) -> float:
        env = make()
        env.reset(seed=0)
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        spent = time.perf_counter() - start
        env.close()
        return spent / (steps * k)

    def batched() -> Any:
        return ShepherdVectorEnv(k)

    def sync() -> Any:
        return SyncVectorEnv([ShepherdEnv for _ in range(k)])

    vec, syn = [], []
    for _ in range(repeats):
        vec.append(timed(batched))
        syn.append(timed(sync))
    return {
        "num_envs": k,
        "vector_env_us": 1e6 * min(vec),
        "sync_vector_env_us": 1e6 * min(syn),
        "speedup": min(syn) / min(vec),
    }


def team_costs(steps: int, repeats: int) -> dict[str, Any]:
    """Microseconds per env-step of ``coordinated`` teams (M dogs, N = 150, 8 episodes)."""
    from policies import CoordinatedPolicy

    out: dict[str, Any] = {}
    base = debie2021().for_flock(150)
    for m in (1, 4):
        rate = episode_rate(base.with_dogs(m), 8, steps, repeats, CoordinatedPolicy())
        out[f"m{m}_n150_us"] = 1e6 / rate
    out["m4_vs_m1"] = out["m4_n150_us"] / out["m1_n150_us"]
    return out
