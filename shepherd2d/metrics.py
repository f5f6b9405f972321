"""What an episode achieved: per-episode metrics and the one summary over episodes.

The per-step bookkeeping kernel (``account``) lives here too, beside the metrics it
accumulates, and so does the kinematic lower bound of an episode's start
(``start_bounds``, :data:`EpisodeMetrics.bound_steps`) that herding efficiency is
measured against (docs/MODEL.md, "Kinematic bound and herding efficiency").
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .compiled import jit
from .kernel_params import P_DELTA, P_DELTA_S, P_GOAL_X, P_GOAL_Y, P_R_S
from .observation import COLLECT, DRIVE, REST
from .route import route_distance
from .terrain import Terrain

STALL_DISTANCE = 0.05
"""A step is *stalled* when no dog and not the true GCM moved more than this (m)."""
STALLED_EPISODE_STEPS = 100
"""An episode whose ``stalled_steps`` exceed this counts as stalled (a deadlock)."""
BOUND_ROUNDING = 1e-9
"""Steps by which the bound's exact sum may exceed a whole number and still round down to
it (``ceil(100.0000000001)`` is rounding, not a 101st step)."""


@dataclass(frozen=True)
class EpisodeMetrics:
    """Outcome of one episode."""

    seed: int
    success: bool
    """Every sheep within the goal radius before the step budget ran out."""
    steps: int
    """Steps taken (the step on which success came, or the budget)."""
    final_gcm_goal: float
    """Distance GCM -> goal at the end (m)."""
    mean_sheep_goal: float
    """Mean sheep -> goal distance at the end (m)."""
    mean_gcm_goal: float
    """GCM -> goal distance averaged over the episode's steps (m)."""
    drive: int
    """Dog-steps spent driving (summed over dogs)."""
    collect: int
    """Dog-steps spent collecting."""
    rest: int
    """Dog-steps spent resting."""
    switches: int
    """Behaviour changes from one step to the next (summed over dogs)."""
    dog_path: float
    """Distance travelled by the dogs (m)."""
    stalled_steps: int = 0
    """Steps of the running episode in which no dog and not the true GCM moved more than
    ``STALL_DISTANCE`` (a dog frozen beside a pinned flock)."""

    final_route_goal: float | None = None
    """Route length GCM -> goal at the end (m): ``final_gcm_goal`` itself where the
    segment is clear (always in open ground), the geodesic round obstacles otherwise
    (None: not recorded, read as ``final_gcm_goal``)."""
    drive_per_dog: tuple[int, ...] = ()
    """Steps each dog spent driving (``drive`` is their sum; empty: not recorded)."""
    collect_per_dog: tuple[int, ...] = ()
    """Steps each dog spent collecting."""
    rest_per_dog: tuple[int, ...] = ()
    """Steps each dog spent resting."""
    switches_per_dog: tuple[int, ...] = ()
    """Each dog's behaviour changes."""
    path_per_dog: tuple[float, ...] = ()
    """Distance each dog travelled (m); ``dog_path`` is their sum."""
    bound_steps: int | None = None
    """Kinematic lower bound on the steps this episode's start needs (issue 20, item 3;
    docs/MODEL.md, "Kinematic bound and herding efficiency"): the largest over the sheep
    i outside the goal radius of ``(d_route(i, goal) - goal_radius) / delta + max(0,
    min_j |dog_j - i| - r_s) / delta_s``, rounded up to whole steps (0 when every sheep
    starts inside).  ``d_route`` is the length along the flock's route round obstacles
    (``route_distance``; the straight line in open ground).  The issue names the farthest
    sheep; the largest term is the same bound made monotone (see :func:`start_bounds`).
    Computed once, from the start.  None: not recorded."""

    @property
    def route_goal(self) -> float:
        """``final_route_goal``, or ``final_gcm_goal`` when it was not recorded."""
        return self.final_gcm_goal if self.final_route_goal is None else self.final_route_goal

    @property
    def stalled(self) -> bool:
        """More than ``STALLED_EPISODE_STEPS`` stalled steps: the episode deadlocked."""
        return self.stalled_steps > STALLED_EPISODE_STEPS

    def to_dict(self) -> dict[str, float | int | bool | list[int] | list[float]]:
        """JSON-ready: the per-dog tuples become lists."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def episode_metrics(
    *,
    seeds: Sequence[int],
    sheep: np.ndarray,
    goal: np.ndarray,
    success: np.ndarray,
    steps: np.ndarray,
    gcm_sum: np.ndarray,
    counts: np.ndarray,
    switches: np.ndarray,
    path: np.ndarray,
    stalled: np.ndarray | None = None,
    route_goal: Sequence[float] | None = None,
    bound_steps: np.ndarray | None = None,
) -> list[EpisodeMetrics]:
    """The metrics of K episodes from the world's accounting arrays (sheep: (K, N, 2);
    per dog: counts (K, M, 3), switches and path (K, M); ``bound_steps`` (K,) from
    :func:`start_bounds`)."""
    out = []
    for k, seed in enumerate(seeds):
        per_dog = counts[k].tolist()
        flock = sheep[k]
        gcm = flock.mean(axis=0)
        n_steps = int(steps[k])
        final = float(np.linalg.norm(gcm - goal))
        out.append(
            EpisodeMetrics(
                seed=seed,
                success=bool(success[k]),
                steps=n_steps,
                final_gcm_goal=final,
                mean_sheep_goal=float(np.linalg.norm(flock - goal, axis=1).mean()),
                mean_gcm_goal=float(gcm_sum[k] / n_steps) if n_steps else final,
                drive=int(counts[k, :, DRIVE].sum()),
                collect=int(counts[k, :, COLLECT].sum()),
                rest=int(counts[k, :, REST].sum()),
                switches=int(switches[k].sum()),
                dog_path=_total(path[k]),
                stalled_steps=0 if stalled is None else int(stalled[k]),
                final_route_goal=final if route_goal is None else _route_or(route_goal[k], final),
                drive_per_dog=tuple(c[DRIVE] for c in per_dog),
                collect_per_dog=tuple(c[COLLECT] for c in per_dog),
                rest_per_dog=tuple(c[REST] for c in per_dog),
                switches_per_dog=tuple(switches[k].tolist()),
                path_per_dog=tuple(path[k].tolist()),
                bound_steps=None if bound_steps is None else int(bound_steps[k]),
            )
        )
    return out


def _total(values: np.ndarray) -> float:
    """Sum in dog order, left to right (one dog: its own float)."""
    total = 0.0
    for v in values.tolist():
        total += v
    return total


def _route_or(route: float, final: float) -> float:
    """The route length, or exactly ``final`` where it is the straight line (up to the
    last bit numpy's norm and the kernel's hypot may differ by)."""
    return final if abs(route - final) <= 1e-9 * max(1.0, final) else float(route)


def episode_efficiency(m: EpisodeMetrics, max_steps: int | None = None) -> float | None:
    """``bound_steps / steps`` of one episode, a failure counted at ``max_steps`` (default:
    its own ``steps``, which is the budget for an episode run to its end); an episode that
    took no step counts one.  None when the bound was not recorded."""
    if m.bound_steps is None:
        return None
    steps = m.steps if m.success or max_steps is None else max_steps
    return m.bound_steps / max(1, steps)


def efficiency(metrics: Sequence[EpisodeMetrics], max_steps: int | None = None) -> float | None:
    """Herding efficiency of a set of episodes: the median over episodes of
    :func:`episode_efficiency` (failures counted at the budget); 1 would be a dog that
    always herds at the kinematic limit.  None when some episode has no ``bound_steps``."""
    values = [episode_efficiency(m, max_steps) for m in metrics]
    if not values or any(v is None for v in values):
        return None
    return float(statistics.median(values))  # type: ignore[type-var]


def summarise(metrics: Sequence[EpisodeMetrics], max_steps: int | None = None) -> dict[str, Any]:
    """Success rate, step statistics, behaviour frequencies and herding efficiency over
    episodes (``max_steps``: the budget a failure counts in ``efficiency``; default its
    own steps).

    The one summary of a set of episodes: the command line prints it and the sweep's
    summary extends it with confidence intervals.  ``median_bound_steps`` and
    ``efficiency`` are None when some episode has no ``bound_steps``.
    """
    if not metrics:
        raise ValueError("metrics: need at least one episode to summarise")
    steps = [m.steps for m in metrics]
    won = [m.steps for m in metrics if m.success]
    decisions = sum(m.drive + m.collect + m.rest for m in metrics) or 1
    return {
        "episodes": len(metrics),
        "success_rate": sum(m.success for m in metrics) / len(metrics),
        "median_steps": float(statistics.median(steps)),
        "mean_steps": float(statistics.fmean(steps)),
        "median_steps_success": float(statistics.median(won)) if won else None,
        "mean_final_gcm_goal": float(statistics.fmean(m.final_gcm_goal for m in metrics)),
        "mean_sheep_goal": float(statistics.fmean(m.mean_sheep_goal for m in metrics)),
        "drive_frequency": sum(m.drive for m in metrics) / decisions,
        "collect_frequency": sum(m.collect for m in metrics) / decisions,
        "rest_frequency": sum(m.rest for m in metrics) / decisions,
        "mean_switches": float(statistics.fmean(m.switches for m in metrics)),
        "stalled_episodes": sum(m.stalled for m in metrics),
        "median_bound_steps": (
            None
            if any(m.bound_steps is None for m in metrics)
            else float(statistics.median(m.bound_steps for m in metrics))  # type: ignore[misc]
        ),
        "efficiency": efficiency(metrics, max_steps),
    }


@jit()
def account(
    pos: np.ndarray,
    prev: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    goal_radius: float,
    active: np.ndarray,
    behaviour: np.ndarray,
    last_behaviour: np.ndarray,
    counts: np.ndarray,
    switches: np.ndarray,
    path: np.ndarray,
    gcm_sum: np.ndarray,
    success: np.ndarray,
    stalled: np.ndarray,
) -> None:
    """Per-step bookkeeping after physics (``prev``: the positions before it): behaviour
    counts (K, M, 3), switches and path (K, M) per dog, stalled steps, success."""
    gx, gy = prm[P_GOAL_X], prm[P_GOAL_Y]
    still2 = STALL_DISTANCE * STALL_DISTANCE
    for k in range(pos.shape[0]):
        if not active[k]:
            continue
        still = True
        for j in range(n_dogs):
            beh = behaviour[k, j]
            counts[k, j, beh] += 1
            if last_behaviour[k, j] >= 0 and last_behaviour[k, j] != beh:
                switches[k, j] += 1
            last_behaviour[k, j] = beh
            b = n_sheep + j
            dx, dy = pos[k, b, 0] - prev[k, b, 0], pos[k, b, 1] - prev[k, b, 1]
            path[k, j] += math.hypot(dx, dy)
            if dx * dx + dy * dy > still2:
                still = False
        all_in = True
        sx, sy, qx, qy = 0.0, 0.0, 0.0, 0.0
        for i in range(n_sheep):
            sx += pos[k, i, 0]
            sy += pos[k, i, 1]
            qx += prev[k, i, 0]
            qy += prev[k, i, 1]
            if math.hypot(pos[k, i, 0] - gx, pos[k, i, 1] - gy) > goal_radius:
                all_in = False
        gcm_sum[k] += math.hypot(sx / n_sheep - gx, sy / n_sheep - gy)
        mx, my = (sx - qx) / n_sheep, (sy - qy) / n_sheep
        if still and not all_in and mx * mx + my * my <= still2:
            stalled[k] += 1
        success[k] = all_in


@jit()
def start_bounds(
    pos: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    goal_radius: float,
    terrain: Terrain,
    which: np.ndarray,
    out: np.ndarray,
) -> None:
    """The kinematic lower bound ``out[k]`` (whole steps) of each episode ``which[k]`` from
    the positions ``pos`` (K, N+M, 2), as :data:`EpisodeMetrics.bound_steps` defines it.

    Why it bounds: a sheep moves only under a dog within r_s (grazing aside), by at most
    delta a step (the rule's step length; the noise readings add zero-mean noise, so no
    more progress in expectation), and a dog moves at most delta_s a step.  So every
    sheep outside the goal region first waits for a dog to come within r_s, then walks
    its way to the region, and the episode lasts at least as long as the longest of
    these.  Issue 20 states it for the farthest sheep; taking the largest over all sheep
    is never less, and it never shrinks when a route makes some way longer (with the
    farthest sheep alone it can: the sheep that is farthest along the route may be
    nearer the dog).  In open ground with the dog starting at the goal (``debie2021``)
    the farthest sheep gives the largest term, so the two agree.  Distances to the goal
    go along the flock's route round obstacles (the same ``route_distance`` as
    perception's); the dog's approach is the straight line (the route field only knows
    distances to the goal, and the straight line is the shorter)."""
    geo, route = terrain.geometry, terrain.route
    gx, gy = prm[P_GOAL_X], prm[P_GOAL_Y]
    delta, delta_s, r_s = prm[P_DELTA], prm[P_DELTA_S], prm[P_R_S]
    for k in range(pos.shape[0]):
        if not which[k]:
            continue
        longest = 0.0  # every sheep already inside: nothing to herd
        for i in range(n_sheep):
            x, y = pos[k, i, 0], pos[k, i, 1]
            if route.cells == 0:
                d = math.hypot(x - gx, y - gy)
            else:
                d = route_distance(
                    x, y, gx, gy, geo, route.cells, route.cell, route.clearance, route.dist
                )
            sheep_way = d - goal_radius
            if sheep_way <= 0.0:
                continue
            near = math.inf
            for j in range(n_dogs):
                b = n_sheep + j
                near = min(near, math.hypot(pos[k, b, 0] - x, pos[k, b, 1] - y))
            steps = sheep_way / delta + max(0.0, near - r_s) / delta_s
            longest = max(longest, steps)
        out[k] = max(0, math.ceil(longest - BOUND_ROUNDING))
