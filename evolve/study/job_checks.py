"""What a filed job's result must be before a resumed sweep or ladder uses it.

A job file (:mod:`evolve.study.jobs`) holds the spec it was made from and its result.
:class:`~evolve.study.jobs.JobStore` compares the spec; :func:`result_problem` checks the
result against what :func:`evolve.study.sweep.execute_job` and
:func:`evolve.study.learners.execute_cell` write for that very job -- every field's type,
length, range and finiteness -- so that a hand-edited or damaged file is refused in one
line instead of failing (or being believed) later.
"""

from __future__ import annotations

import math
from typing import Any

from ..core.config import RunConfig
from ..watch.checkpoint import check_entry, check_row

EPISODE_COUNTS = (
    "steps",
    "drive",
    "collect",
    "rest",
    "switches",
    "stalled_steps",
)
"""Episode metrics an evaluation job files as whole numbers >= 0."""
EPISODE_DISTANCES = (
    "final_gcm_goal",
    "final_route_goal",
    "mean_sheep_goal",
    "mean_gcm_goal",
    "dog_path",
)
"""Episode metrics an evaluation job files as distances (finite, >= 0)."""


def _count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def result_problem(job: Any, result: Any) -> str | None:
    """Why ``result`` is not what ``job`` writes (a phrase naming the field), or None."""
    if not isinstance(result, dict):
        return "result"
    try:
        spec = job.spec
        if spec.get("kind") == "ga" and isinstance(job.payload, RunConfig):
            _ga(job.payload, result)
        elif spec.get("kind") == "eval":
            scenario, seeds = job.payload
            _episodes(result, list(seeds), scenario.max_steps)
        elif "learner" in spec:
            _, count = spec["seeds"]
            bound = spec.get("policy") == "bound"  # the bound's steps are the bounds
            _cell(result, count, None if bound else job.payload.max_steps)
    except ValueError as exc:
        return str(exc.args[0]) if exc.args else "result"
    except (KeyError, TypeError, AttributeError, IndexError) as exc:
        return f"result ({type(exc).__name__}: {exc})"
    if "seconds" in result and not (_finite(result["seconds"]) and result["seconds"] >= 0):
        return "result.seconds"
    return None


def _ga(config: RunConfig, result: dict[str, Any]) -> None:
    history = result["history"]
    if not (isinstance(history, list) and len(history) == config.generations):
        raise ValueError("result.history")
    for i, row in enumerate(history):
        check_row(row, i + 1, history[i - 1] if i else None, f"result.history[{i}]")
    check_entry(
        config, result["best"], config.generations, "result.best", validated=False, chosen=True
    )
    for key in ("episodes", "env_steps"):
        if not _count(result[key]):
            raise ValueError(f"result.{key}")


def _episodes(result: dict[str, Any], seeds: list[int], max_steps: int) -> None:
    episodes = result["episodes"]
    if not (isinstance(episodes, list) and len(episodes) == len(seeds)):
        raise ValueError("result.episodes")
    for i, (ep, seed) in enumerate(zip(episodes, seeds, strict=True)):
        where = f"result.episodes[{i}]"
        if not isinstance(ep, dict) or ep.get("seed") != seed:
            raise ValueError(f"{where}.seed")
        if not isinstance(ep.get("success"), bool):
            raise ValueError(f"{where}.success")
        for key in EPISODE_COUNTS:
            if key in ep and not _count(ep[key]):
                raise ValueError(f"{where}.{key}")
        if not (_count(ep.get("steps")) and ep["steps"] <= max_steps):
            raise ValueError(f"{where}.steps")
        for key in EPISODE_DISTANCES:
            if key in ep and not (_finite(ep[key]) and ep[key] >= 0):
                raise ValueError(f"{where}.{key}")
        if not (_finite(ep.get("fitness")) and ep["fitness"] <= 2.0):
            raise ValueError(f"{where}.fitness")
        if "bound_steps" in ep and not (ep["bound_steps"] is None or _count(ep["bound_steps"])):
            raise ValueError(f"{where}.bound_steps")


def _cell(result: dict[str, Any], count: int, max_steps: int | None) -> None:
    for key in ("success", "steps", "bound_steps"):
        values = result[key]
        if not (isinstance(values, list) and len(values) == count):
            raise ValueError(f"result.{key}")
        if not all(_count(v) for v in values):
            raise ValueError(f"result.{key}")
    if not all(v in (0, 1) for v in result["success"]):
        raise ValueError("result.success")
    if max_steps is not None and not all(v <= max_steps for v in result["steps"]):
        raise ValueError("result.steps")


__all__ = ["result_problem"]
