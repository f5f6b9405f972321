"""What the lookahead oracle costs per env-step against a plain batched env-step under
Strombom, both from the same start, measured side by side in one run."""

from __future__ import annotations

import time
from typing import Any

from ...runner import bind_policy
from ...scenario import Scenario
from ...snapshot import snapshot_support
from ...world import World
from .timing import BATCH


def lookahead_costs(
    paper: Scenario, steps: int, repeats: int, name: str = "lookahead"
) -> dict[str, Any]:
    """Microseconds per env-step of a world of ``BATCH`` 20-sheep episodes under the
    lookahead ``name`` (default: its defaults) and under ``strombom``, over the same
    ``steps`` steps from the episodes' start (rounded up to whole decisions; the scratch
    world is built once, before the timing), alternating, the best of ``repeats`` each;
    and their ratio."""
    from policies import StrombomPolicy, get_policy

    supported, reason = snapshot_support()
    if not supported:
        return {"supported": False, "reason": reason}
    oracle, plain = get_policy(name), StrombomPolicy()
    steps = -(-steps // oracle.every) * oracle.every
    scenario = paper.replace(max_steps=10 * (steps + oracle.horizon))
    world = World(scenario, list(range(BATCH)))
    start = world.snapshot()
    t0 = time.perf_counter()
    bind_policy(oracle, world)
    bind_s = time.perf_counter() - t0

    def stepping(policy: Any) -> float:
        world.restore(start)
        bind_policy(policy, world)
        t0 = time.perf_counter()
        for _ in range(steps):
            world.step(policy(world.observe()))
        return (time.perf_counter() - t0) / (steps * BATCH)

    stepping(plain)  # warm: the kernels' first calls are not timed
    best = {"plain": float("inf"), "oracle": float("inf")}
    for _ in range(repeats):
        best["plain"] = min(best["plain"], stepping(plain))
        best["oracle"] = min(best["oracle"], stepping(oracle))
    return {
        "supported": True,
        "reason": reason,
        "policy": oracle.name,
        "episodes": BATCH,
        "steps": steps,
        "scratch_steps_per_decision": oracle.scratch_steps / max(1, oracle.decisions),
        "bind_ms": 1e3 * bind_s,
        "strombom_us": 1e6 * best["plain"],
        "lookahead_us": 1e6 * best["oracle"],
        "lookahead_in_env_steps": best["oracle"] / best["plain"],
    }
