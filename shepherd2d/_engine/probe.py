"""Small world-like probe spaces, driven so that their bodies press on each other and on
two obstacles: what the self-check (:mod:`.selfcheck`) reads and round-trips, and where
:func:`reference` learns the words every space of the world shares."""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from .layout import FFI, SP_DYNAMIC_SHAPES
from .memory import address, word

if TYPE_CHECKING:
    from ..obstacles import Obstacle
    from ..physics import EpisodeSpace


def probe_space(seed: int) -> tuple[EpisodeSpace, list[Obstacle]]:
    """A small world-like space: walls, two obstacles, bodies packed to touch."""
    from ..obstacles import CircleObstacle, PolygonObstacle
    from ..physics import EpisodeSpace

    rng = np.random.default_rng(seed)
    bodies = []
    for i in range(12):
        x = 8.0 + 1.1 * (i % 4) + 0.01 * rng.random()
        y = 8.0 + 1.1 * (i // 4) + 0.01 * rng.random()
        bodies.append((np.array([x, y]), 0.6, 1.0 if i < 10 else 4.0))
    episode = EpisodeSpace(size=30.0, solver_iterations=10, bodies=bodies)
    obstacles: list[Obstacle] = [
        PolygonObstacle(points=((14.0, 6.0), (20.0, 6.0), (20.0, 12.0), (14.0, 12.0))),
        CircleObstacle(center=(9.5, 15.5), radius=2.5),
    ]
    for o in obstacles:
        episode.add_obstacle(o)
    return episode, obstacles


def drive(episode: EpisodeSpace, steps: int, seed: int) -> np.ndarray:
    """Push the probe's bodies at each other and into the obstacles for ``steps`` steps
    (two sub-steps each, as the world does); their positions after each."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        for body in episode.bodies:
            target = np.array([15.0, 11.0]) - np.array(body.position)
            v = 2.0 * target / max(1.0, float(np.linalg.norm(target))) + rng.normal(0, 0.5, 2)
            body.velocity = (float(v[0]), float(v[1]))
        for _ in range(2):
            episode.space.step(0.5)
        out.append([tuple(b.position) for b in episode.bodies])
    return np.array(out)


@lru_cache(maxsize=1)
def reference() -> np.ndarray:
    """What every space of the world shares: its arbiters' handlers (pymunk's defaults,
    globals of the engine) and user data (none), then the class of its tree index."""
    episode, _ = probe_space(0)
    drive(episode, 3, 0)
    tree = word(address(episode.space._space) + SP_DYNAMIC_SHAPES)
    klass = word(tree)
    arbiters = episode.space._get_arbiters()
    if not arbiters:
        raise RuntimeError("the probe space made no contacts")
    a = FFI.cast("struct Arbiter *", address(arbiters[0]))
    handlers = [
        int(FFI.cast("uintptr_t", h)) for h in (a.handlerAB, a.handlerBA, a.handlerA, a.handlerB)
    ]
    return np.array([*handlers, 0, klass], dtype=np.int64)
