"""``python -m shepherd2d warmup``: compile every kernel of the simulator once, ahead.

numba compiles a kernel the first time it runs and caches it on disk (:mod:`.._cache`); on
an empty cache a first command spends about a minute compiling.  This runs a short piece
of every path the commands take -- the open paddock and each noise reading, obstacles with
the flock's route and the dog's planner (dense and sparse), a drop, several dogs and a
large flock, snapshots and restores, a network policy, a rendered frame -- and then leaves
a marker in the cache folder, so that the first line of :mod:`..firstrun` is not said again.
``make setup`` runs it.  Every kernel also compiles on demand, so skipping it costs only
that first minute.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path
from typing import Any

from .. import _cache

HELP = "compile the simulator's kernels once, ahead (make setup runs it)"


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "warmup",
        help=HELP,
        description="Compile every compiled kernel of the simulator into the on-disk cache "
        "(about a minute on an empty cache, a few seconds once it is warm), so that no "
        "command pauses to compile later.  Prints how long it took and where the cache is.",
    )
    p.set_defaults(func=cmd_warmup)


def _steps(world: Any, policy: Any, steps: int) -> None:
    for _ in range(steps):
        if world.done:
            break
        world.step(policy(world.observe()))


def warm_up() -> float:
    """Run every path once (see the module docstring) and mark the cache warm; seconds."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    from policies import get_policy

    from ..runner import run_episodes
    from ..scenario import debie2021, load_scenario
    from ..world import World
    from .bench.build import random_rocks

    start = time.perf_counter()
    strombom, cadsheep = get_policy("strombom"), get_policy("cadsheep")
    for reading in ("displacement", "heading", "influence", "literal", "calibrated"):
        base = debie2021().replace(actuation_noise=0.5, perception_noise=0.3, max_steps=40)
        sc = base.replace(model=dataclasses.replace(base.model, noise_model=reading))
        _steps(World(sc, [0, 1]), strombom, 40)
    world = World(debie2021().replace(actuation_noise=0.3, max_steps=60), [2, 3])
    _steps(world, get_policy("rest"), 5)
    _steps(world, cadsheep, 20)
    snap = world.snapshot()
    world.restore(snap)
    world.restore(world.snapshot([0]), into=[1])
    _steps(world, get_policy("nn:0.5"), 20)
    for name in ("rocks", "wall_gap"):
        _steps(World(load_scenario(name).replace(max_steps=60), [0]), strombom, 60)
    from ..obstacles import CircleObstacle

    dropped = World(debie2021().replace(max_steps=30), [0])
    _steps(dropped, strombom, 5)
    dropped.add_obstacle(CircleObstacle(center=(250.0, 250.0), radius=20.0))
    _steps(dropped, strombom, 10)
    _steps(World(random_rocks(60).replace(max_steps=20), [0]), strombom, 20)
    team = debie2021().with_dogs(3).for_flock(150).replace(max_steps=30)
    _steps(World(team, [0]), get_policy("coordinated"), 30)
    run_episodes(debie2021().replace(max_steps=20), strombom, [0], trace=True)
    from ..render import Renderer

    renderer = Renderer(debie2021(), size=(160, 160))
    renderer.frame(World(debie2021(), [0]), 0, policy_name="warmup")
    renderer.close()
    seconds = time.perf_counter() - start
    marker = Path(_cache.CACHE_DIR) / _cache.WARM_MARKER
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text(f"{seconds:.1f}\n")
    except OSError:
        pass  # a read-only cache: nothing to mark, the kernels compile on demand
    return seconds


def cmd_warmup(args: argparse.Namespace) -> int:
    state = _cache.cache_state()
    seconds = warm_up()
    was = {"warm": "warm already", "partial": "partly cached", "empty": "empty"}.get(state, state)
    print(f"kernels compiled in {seconds:.1f} s (the cache was {was}): {_cache.CACHE_DIR}")
    return 0
