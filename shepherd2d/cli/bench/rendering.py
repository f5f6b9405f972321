"""Frames drawn per second at 640x640 (drawing + array copy, no encoding): the paper's
flock over a whole episode, and a flock of 10,000."""

from __future__ import annotations

import time
from typing import Any

from ...scenario import debie2021
from ...world import World


def bench_render(quick: bool = False) -> dict[str, Any]:
    """Frames drawn per second at 640x640 (drawing + array copy; no encoding).

    A 2000-step debie2021 episode under Strombom; every step is drawn (every 10th
    with ``quick``).  Only the ``frame()`` calls are timed.
    """
    from policies import StrombomPolicy

    from ...render import Renderer

    scenario = debie2021()
    policy = StrombomPolicy()
    world = World(scenario, [0])
    renderer = Renderer(scenario, size=(640, 640))
    every = 10 if quick else 1
    world.observe()
    renderer.frame(world, 0, policy.name)  # background, fonts
    elapsed, frames = 0.0, 0
    while not world.done:
        world.step(policy(world.observe()))
        if world.t % every == 0 or world.done:
            start = time.perf_counter()
            renderer.frame(world, 0, policy.name)
            elapsed += time.perf_counter() - start
            frames += 1
    renderer.close()
    return {
        "frames_per_s_640": frames / elapsed,
        "ms_per_frame_640": 1e3 * elapsed / frames,
        "frames_drawn": frames,
        "episode_steps": int(world.steps[0]),
    }


def bench_render_large(
    *, n_sheep: int = 10_000, frames: int = 100, quick: bool = False
) -> dict[str, Any]:
    """Frames drawn per second at 640x640 for a large flock (drawing + array copy; no
    encoding).

    debie2021 in a 2000 m paddock with ``n_sheep`` sheep and a goal large enough to hold
    them (2 f_N), under Strombom.  The world takes one step before each frame (the
    flock moves, sheep enter the goal); only the ``frame()`` calls are timed.  ``quick``
    draws a fifth of ``frames``.
    """
    from policies import StrombomPolicy

    from ...render import Renderer

    base = debie2021().with_paddock(2000.0)
    scenario = base.replace(
        n_sheep=n_sheep,
        goal_radius=max(base.goal_radius, 2.0 * base.model.f_n(n_sheep)),
        max_steps=10_000,
    )
    count = max(1, frames // 5) if quick else max(1, frames)
    policy = StrombomPolicy()
    world = World(scenario, [0])
    renderer = Renderer(scenario, size=(640, 640))
    world.step(policy(world.observe()))
    renderer.frame(world, 0, policy.name)  # background, fonts, the compiled sprite writer
    elapsed = 0.0
    for _ in range(count):
        if not world.done:
            world.step(policy(world.observe()))
        start = time.perf_counter()
        renderer.frame(world, 0, policy.name)
        elapsed += time.perf_counter() - start
    renderer.close()
    return {
        "n_sheep": n_sheep,
        "frames_per_s_640": count / elapsed,
        "ms_per_frame_640": 1e3 * elapsed / count,
        "frames_drawn": count,
    }
