"""The fast physics I/O path against pymunk's public batch API (``bench --io``): what a
pymunk release outside ``physics.VERIFIED_PYMUNK`` costs."""

from __future__ import annotations

from typing import Any

from ... import physics
from ...scenario import debie2021
from .timing import BATCH, compile_kernels, episode_rate


def compare_io_paths(episodes: int = BATCH, steps: int = 500, repeats: int = 7) -> dict[str, Any]:
    """Env-steps per second of batched debie2021 (Strombom) on the fast physics I/O path
    and on the public pymunk API, measured alternately in one run (so that a slow spell
    hits both alike): what a pymunk release outside ``VERIFIED_PYMUNK`` costs."""
    report: dict[str, Any] = {"physics_io": physics.io_path(), "episodes": episodes, "steps": steps}
    if not physics.FAST:  # the fast path is not allowed here: nothing to compare with
        return report
    paper = debie2021()
    compile_kernels()
    fast = public = 0.0
    saved = physics.FAST
    try:
        for _ in range(repeats):
            physics.FAST = True
            fast = max(fast, episode_rate(paper, episodes, steps, 1))
            physics.FAST = False
            public = max(public, episode_rate(paper, episodes, steps, 1))
    finally:
        physics.FAST = saved
    report.update(fast_env_steps_per_s=fast, public_env_steps_per_s=public, ratio=fast / public)
    return report
