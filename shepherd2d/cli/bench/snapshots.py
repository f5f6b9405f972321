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

WARM_UP = 1000
"""Steps run before the snapshot: the flocks are pressed towards the goal, bodies touch
and their contacts are cached (in most episodes by step 1000 on debie2021)."""


def snapshot_costs(
    paper: Scenario, steps: int, repeats: int, warm_up: int = WARM_UP
) -> dict[str, Any]:
    """Microseconds of ``world.snapshot([e])`` and ``world.restore(snapshot, into=[e])``
    of one episode of a world of ``BATCH`` 20-sheep episodes under Strombom, ``warm_up``
    steps in (``e``: the episode with the most cached contacts), and of one batched
    env-step (a whole step of the world over ``BATCH``, policy included) over the first
    ``steps`` steps of the episodes and over ``steps`` steps from the snapshot's state;
    alternating runs, the best of ``repeats`` each.  The ratio is taken to the cheaper
    of the two env-steps."""
    from policies import StrombomPolicy

    supported, reason = snapshot_support()
    if not supported:
        return {"supported": False, "reason": reason}
    policy = StrombomPolicy()
    scenario = paper.replace(max_steps=warm_up + 10 * steps)
    world = World(scenario, list(range(BATCH)))
    start = world.snapshot()
    for _ in range(warm_up):
        world.step(policy(world.observe()))
    world.observe()
    here = world.snapshot()
    e = max(range(BATCH), key=lambda k: (len(here.engines[k].arbiters), -k))
    one = world.snapshot([e])
    calls = max(20, steps // 5)

    def stepping(state: Any) -> float:
        world.restore(state)
        t0 = time.perf_counter()
        for _ in range(steps):
            world.step(policy(world.observe()))
        return (time.perf_counter() - t0) / (steps * BATCH)

    best = dict.fromkeys(("snapshot", "restore", "step_start", "step_here"), float("inf"))
    for _ in range(repeats):
        best["step_start"] = min(best["step_start"], stepping(start))
        best["step_here"] = min(best["step_here"], stepping(here))
        world.restore(here)
        t0 = time.perf_counter()
        for _ in range(calls):
            world.snapshot([e])
        t1 = time.perf_counter()
        for _ in range(calls):
            world.restore(one, into=[e])
        t2 = time.perf_counter()
        best["snapshot"] = min(best["snapshot"], (t1 - t0) / calls)
        best["restore"] = min(best["restore"], (t2 - t1) / calls)
    step = min(best["step_start"], best["step_here"])
    return {
        "supported": True,
        "reason": reason,
        "episodes": BATCH,
        "at_step": warm_up,
        "cached_contacts": len(one.engines[0].arbiters),
        "snapshot_us": 1e6 * best["snapshot"],
        "restore_us": 1e6 * best["restore"],
        "env_step_start_us": 1e6 * best["step_start"],
        "env_step_here_us": 1e6 * best["step_here"],
        "env_step_us": 1e6 * step,
        "snapshot_plus_restore_in_env_steps": (best["snapshot"] + best["restore"]) / step,
    }
