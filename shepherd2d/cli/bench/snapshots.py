"""What an exact snapshot and a restore of one episode cost against a batched env-step,
measured side by side (the issue's target: a snapshot plus a restore of a 20-sheep
episode below 10 batched env-steps)."""

from __future__ import annotations

import time
from typing import Any

from ...scenario import Scenario
from ...snapshot import snapshot_support
from ...world import World
from .timing import BATCH

WARM_UP = 300
"""Steps run before measuring: the flock is gathered, the dog at work, contacts cached."""


def snapshot_costs(paper: Scenario, steps: int, repeats: int) -> dict[str, Any]:
    """Microseconds of ``world.snapshot([e])`` and ``world.restore(snapshot, into=[e])``
    of one episode of a batched world of ``BATCH`` 20-sheep episodes under Strombom, and
    of one batched env-step of the same world (its whole step over ``BATCH``), in
    alternating runs, the best of ``repeats`` each.  ``e`` is the episode with the most
    cached contacts after ``WARM_UP`` steps."""
    from policies import StrombomPolicy

    supported, reason = snapshot_support()
    if not supported:
        return {"supported": False, "reason": reason}
    policy = StrombomPolicy()
    world = World(paper.replace(max_steps=WARM_UP + 10 * steps), list(range(BATCH)))
    for _ in range(WARM_UP):
        world.step(policy(world.observe()))
    world.observe()
    start = world.snapshot()
    e = max(range(BATCH), key=lambda k: (len(start.engines[k].arbiters), -k))
    one = world.snapshot([e])
    calls = max(20, steps // 5)
    best = {"snapshot": float("inf"), "restore": float("inf"), "env_step": float("inf")}
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            world.step(policy(world.observe()))
        t1 = time.perf_counter()
        best["env_step"] = min(best["env_step"], (t1 - t0) / (steps * BATCH))
        world.restore(start)
        t0 = time.perf_counter()
        for _ in range(calls):
            world.snapshot([e])
        t1 = time.perf_counter()
        for _ in range(calls):
            world.restore(one, into=[e])
        t2 = time.perf_counter()
        best["snapshot"] = min(best["snapshot"], (t1 - t0) / calls)
        best["restore"] = min(best["restore"], (t2 - t1) / calls)
        world.restore(start)
    step = best["env_step"]
    return {
        "supported": True,
        "reason": reason,
        "episodes": BATCH,
        "cached_contacts": len(one.engines[0].arbiters),
        "snapshot_us": 1e6 * best["snapshot"],
        "restore_us": 1e6 * best["restore"],
        "env_step_us": 1e6 * step,
        "snapshot_plus_restore_in_env_steps": (best["snapshot"] + best["restore"]) / step,
    }
