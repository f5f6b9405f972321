"""The paper arena's rates (debie2021, N = 20, Strombom; one episode and a batch) and
the batched cost per env-step for growing flocks in the same paddock."""

from __future__ import annotations

from typing import Any

from ...scenario import Scenario
from .timing import BATCH, episode_rate

COST_SIZES = (10, 20, 50, 150, 500)
"""Flock sizes of the batched cost per env-step (the paper's paddock)."""


def arena_rates(paper: Scenario, steps: int, repeats: int) -> dict[str, float]:
    """Env-steps per second of one episode and of ``BATCH`` batched."""
    return {
        "single_env_steps_per_s": episode_rate(paper, 1, steps, repeats),
        f"batched{BATCH}_env_steps_per_s": episode_rate(paper, BATCH, steps, repeats),
    }


def cost_per_env_step(paper: Scenario, steps: int, repeats: int) -> dict[str, Any]:
    """Microseconds per env-step, batched, for each of ``COST_SIZES`` (fewer episodes and
    steps for the larger flocks)."""
    out: dict[str, Any] = {}
    for n in COST_SIZES:
        episodes = BATCH if n <= 50 else (8 if n <= 150 else 4)
        n_steps = steps if n <= 50 else steps // 5
        # A goal large enough to hold the flock (2 f_N); the runs end on the budget anyway.
        sized = paper.replace(
            n_sheep=n, goal_radius=max(paper.goal_radius, 2.0 * paper.model.f_n(n))
        )
        rate = episode_rate(sized, episodes, n_steps, repeats)
        out[str(n)] = {"episodes": episodes, "us": 1e6 / rate}
    return out
