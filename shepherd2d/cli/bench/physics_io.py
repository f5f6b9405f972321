"""The physics stage's three ways through pymunk (``bench --io``): the compiled step over
every space (:func:`~shepherd2d.physics.advance_spaces`), the Python loop over the same C
calls (:class:`~shepherd2d.physics.SpaceIO`), and pymunk's public batch API, which is what
a pymunk release outside ``physics.VERIFIED_PYMUNK`` gets."""

from __future__ import annotations

from typing import Any

from ... import physics
from ...scenario import debie2021
from .timing import BATCH, compile_kernels, episode_rate


def compare_io_paths(episodes: int = BATCH, steps: int = 500, repeats: int = 7) -> dict[str, Any]:
    """Env-steps per second of batched debie2021 (Strombom) through the compiled step, the
    Python loop over the fast path's C calls and the public pymunk API, measured in turn
    in one run (so that a slow spell hits all alike)."""
    report: dict[str, Any] = {"physics_io": physics.io_path(), "episodes": episodes, "steps": steps}
    if not physics.FAST:  # the fast path is not allowed here: nothing to compare with
        return report
    paper = debie2021()
    compile_kernels()
    rates = {"compiled": 0.0, "fast": 0.0, "public": 0.0}
    switches = {"compiled": (True, True), "fast": (True, False), "public": (False, False)}
    saved = physics.FAST, physics.COMPILED
    try:
        for _ in range(repeats):
            for path, (fast, compiled) in switches.items():
                physics.FAST, physics.COMPILED = fast, compiled
                rates[path] = max(rates[path], episode_rate(paper, episodes, steps, 1))
    finally:
        physics.FAST, physics.COMPILED = saved
    report.update({f"{path}_env_steps_per_s": rate for path, rate in rates.items()})
    report.update(
        ratio=rates["fast"] / rates["public"], compiled_ratio=rates["compiled"] / rates["fast"]
    )
    return report
