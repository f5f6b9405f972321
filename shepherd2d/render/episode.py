"""Rendered episodes: policies stepped on a seeded world, a frame drawn every few steps.

The policies come in as objects (callables with a ``name``); turning a policy name
into one is the command line's job (``policies.get_policy``), so the renderer does
not depend on the policies package.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from ..metrics import EpisodeMetrics
from ..observation import Policy
from ..runner import bind_policy
from ..scenario import MAX_STEPS, Scenario
from ..world import World
from .renderer import Renderer
from .video import check_fps, check_hold, check_output, check_size, write_video

MAX_GIF_BYTES = 2 * 2**30
"""Most memory a GIF's frames may take: Pillow writes a GIF in one go, so every frame is
held (one byte per pixel) until the end; 2 GiB is ~5,000 frames of 640 x 640.  An MP4
streams its frames and has no such bound."""


def check_every(every: int) -> int:
    """``every`` (draw a frame every so many steps) as an int in [1, MAX_STEPS] (a larger
    one draws the first and last frames only); ValueError otherwise."""
    if (
        isinstance(every, bool)
        or not isinstance(every, int | float | np.integer | np.floating)
        or not math.isfinite(every)
        or int(every) != every
        or not 1 <= every <= MAX_STEPS
    ):
        raise ValueError(f"every: must be a whole number in [1, {MAX_STEPS}], got {every!r}")
    return int(every)


def video_frames(max_steps: int, every: int, hold: float, fps: float) -> int:
    """Most frames an episode of ``max_steps`` steps draws (one every ``every`` steps, the
    first and the last) plus the ``hold`` seconds of its last one."""
    return -(-max_steps // every) + 2 + round(hold * fps)


def gif_problem(frames: int, size: Sequence[int]) -> str | None:
    """Why ``frames`` frames of ``size`` (the whole video's) are too many for a GIF, or
    None."""
    need = frames * int(size[0]) * int(size[1])
    if need <= MAX_GIF_BYTES:
        return None
    return (
        f"a GIF of up to {frames} frames of {size[0]}x{size[1]} holds about "
        f"{need / 1e9:.3g} GB until it is written, more than {MAX_GIF_BYTES / 1e9:.3g} GB "
        "(draw fewer frames with --every, or write an .mp4)"
    )


def check_policy(policy: Policy) -> Policy:
    """``policy`` if it is callable; a name must be resolved first (``policies.get_policy``)."""
    if not callable(policy):
        raise TypeError(
            f"policy: expected a policy object (a callable with a name), got {policy!r}; "
            "resolve a policy name with policies.get_policy"
        )
    return policy


def _policy_name(policy: Policy) -> str:
    return str(getattr(policy, "name", type(policy).__name__))


def _side_by_side(frames: Sequence[np.ndarray]) -> np.ndarray:
    """One panel as it is (no copy), several joined left to right."""
    return frames[0] if len(frames) == 1 else np.hstack(frames)


def episode_frames(
    scenario: Scenario,
    policies: Sequence[Policy],
    seed: int,
    *,
    size: Sequence[int] = (640, 640),
    every: int = 1,
    results: list[list[EpisodeMetrics]] | None = None,
    progress: bool = False,
    route: bool = False,
) -> Iterator[np.ndarray]:
    """Run one episode per policy (same seed) and yield frames, side by side if several.

    A frame is drawn before the first step, after every ``every``-th step and after
    the last; an episode that ends first holds its last frame.  Each world is stepped
    exactly as :func:`shepherd2d.runner.run_world` does, so metrics are unchanged.
    When the generator is exhausted, ``results`` (if given) receives the metrics.
    """
    from tqdm import tqdm

    every = check_every(every)
    size = check_size(size)
    worlds = [World(scenario, [int(seed)]) for _ in policies]
    if len(policies) > 1 and policies[0] is policies[1] and hasattr(policies[0], "bind"):
        raise ValueError(  # one policy object bound to two worlds would read the wrong one
            "compare: the same world-reading policy object cannot drive both panels "
            "(make a second one)"
        )
    for world, policy in zip(worlds, policies, strict=True):
        bind_policy(policy, world)
    renderers = [Renderer(scenario, size=size, route=route) for _ in policies]
    names = [_policy_name(p) for p in policies]
    bar = tqdm(  # on a terminal only (None), so piped stderr stays one line per message
        total=scenario.max_steps,
        disable=None if progress else True,
        unit="step",
        leave=False,
        desc="render",
    )

    def draw(i: int) -> np.ndarray:
        return renderers[i].frame(worlds[i], 0, names[i])

    try:
        last = []
        for i, world in enumerate(worlds):
            world.observe()  # what run_world computes first anyway (cached for step 0)
            last.append(draw(i))
        yield _side_by_side(last)
        t = 0
        while not all(w.done for w in worlds):
            for i, (world, policy) in enumerate(zip(worlds, policies, strict=True)):
                if world.done:
                    continue
                world.step(policy(world.observe()))
                if world.done:  # its final state, held from now on
                    last[i] = draw(i)
            t += 1
            bar.update(1)
            finished = all(w.done for w in worlds)
            if finished or t % every == 0:
                for i, world in enumerate(worlds):
                    if not world.done:
                        last[i] = draw(i)
                yield _side_by_side(last)
    finally:
        bar.close()
        for r in renderers:
            r.close()
    if results is not None:
        results.append([w.metrics()[0] for w in worlds])


def render_episode(
    scenario: Scenario,
    policy: Policy,
    seed: int,
    out: str | Path,
    fps: float = 30.0,
    size: Sequence[int] = (640, 640),
    every: int = 1,
    compare: Policy | None = None,
    progress: bool = True,
    *,
    hold: float = 0.0,
    route: bool = False,
) -> list[EpisodeMetrics]:
    """Render one seeded episode of ``policy`` to ``out`` (.mp4 or .gif).

    With ``compare`` (a second policy) both run on the same seed and are drawn side
    by side, ``policy`` on the left; ``size`` is the size of one panel.  Returns the
    metrics, one per policy, identical to :func:`shepherd2d.runner.run_episodes`.
    Everything is validated before the simulation starts.
    """
    suffix = check_output(out)
    check_fps(fps, suffix)
    size = check_size(size)
    every = check_every(every)
    check_hold(hold)
    policies = [check_policy(policy)] + ([] if compare is None else [check_policy(compare)])
    check_size((size[0] * len(policies), size[1]))
    if suffix == ".gif":
        problem = gif_problem(
            video_frames(scenario.max_steps, every, hold, fps), (size[0] * len(policies), size[1])
        )
        if problem is not None:
            raise ValueError(f"frames: {problem}")
    results: list[list[EpisodeMetrics]] = []
    frames = episode_frames(
        scenario,
        policies,
        seed,
        size=size,
        every=every,
        results=results,
        progress=progress,
        route=route,
    )
    try:
        write_video(frames, out, fps, hold=hold)
    finally:
        frames.close()  # the progress bar is cleared before any message about a stop
    return results[0]
