"""Where a batched step's time goes: the compiled kernels and the engine beside the
plain-numpy sheep rule, and the whole step stage by stage beside the least any
pymunk-based step can cost (a bare pymunk loop over as many bodies).

The stage times come from :class:`~shepherd2d.world.StageTimes`, the world's own clock
of its stages, over ordinary steps: nothing of the world is replayed or replaced.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ... import physics, reference
from ...physics import SpaceIO
from ...scenario import Scenario, debie2021
from ...world import StageTimes, World

BREAKDOWN_WARMUP = 50
"""Steps a world takes before the breakdown is measured (mid-episode, flock gathered)."""
BREAKDOWN_REPEATS = 3
"""Runs of the breakdown's steps (and of the numpy reference); the least is kept."""
FLOOR_EPISODES = 64
"""Episodes of the whole-step measurement and of the bare pymunk floor beside it."""
STAGES = ("observe", "policy", "displacements", "physics", "rest")
"""The whole step's parts, in the order they run (``rest``: the rest of ``World.step``)."""


def breakdown(scenario: Scenario, episodes: int, steps: int) -> dict[str, float]:
    """Microseconds per env-step, on a batched world under Strombom after
    ``BREAKDOWN_WARMUP`` steps: pymunk's part of the physics (velocity writes, sub-steps,
    bulk position reads; ``physics_us``) and the compiled kernels (perception and the
    displacements; ``kernel_us``) over ``steps`` further steps, and the plain-numpy
    reference of the sheep rule on the state reached; each the least of
    ``BREAKDOWN_REPEATS`` runs."""
    from policies import StrombomPolicy

    world = World(scenario.replace(max_steps=10_000), list(range(episodes)))
    policy = StrombomPolicy()
    for _ in range(BREAKDOWN_WARMUP):
        world.step(policy(world.observe()))
    physics_s = kernel_s = math.inf
    for _ in range(BREAKDOWN_REPEATS):
        times = StageTimes()
        before = int(world.steps.sum())
        for _ in range(steps):
            world.step(policy(world.observe(stage_times=times)), stage_times=times)
        env_steps = max(1, int(world.steps.sum()) - before)
        physics_s = min(physics_s, times.engine / env_steps)
        kernel_s = min(kernel_s, (times.perceive + times.displacements) / env_steps)

    def numpy_reference() -> float:
        start = time.perf_counter()
        for _ in range(steps):
            for k in range(episodes):
                reference.sheep_displacement(
                    world.sheep[k], world.dogs[k], world.heading[k], scenario.model
                )
        return (time.perf_counter() - start) / (steps * episodes)

    reference_s = min(numpy_reference() for _ in range(BREAKDOWN_REPEATS)) if steps else 0.0
    return {
        "physics_us": 1e6 * physics_s,
        "kernel_us": 1e6 * kernel_s,
        "numpy_reference_us": 1e6 * reference_s,
    }


def bare_pymunk_floor(episodes: int, bodies: int, steps: int, *, direct: bool = False) -> float:
    """Microseconds per env-step of the least any pymunk-based step can cost: per episode
    a plain ``pymunk.Space`` of ``bodies`` circles (no walls, no contacts), velocities
    set in bulk, one step, positions read in bulk -- through pymunk's public batch API
    and ``Space.step``, or (``direct``) through the simulator's own direct calls of the
    same C functions (:class:`~shepherd2d.physics.SpaceIO`), the stricter floor."""
    import pymunk
    import pymunk.batch as pmb

    rng = np.random.default_rng(0)
    items = []
    for _ in range(episodes):
        space = pymunk.Space()
        for b in range(bodies):
            body = pymunk.Body(1.0, math.inf)
            body.position = (50.0 + 10.0 * (b % 8), 50.0 + 10.0 * (b // 8))
            space.add(body, pymunk.Circle(body, 0.5))
        velocities = rng.uniform(-0.05, 0.05, (bodies, 2))
        buffer = pmb.Buffer()
        buffer.set_float_buf(velocities.reshape(-1))
        items.append(
            (space, buffer, pmb.Buffer(), SpaceIO(space, velocities, fast=physics.FAST), velocities)
        )
    start = time.perf_counter()
    for _ in range(steps):
        for space, buffer, positions, io, out in items:
            if direct:
                io.advance(1, trial=False)
                io.read_into(out)
                continue
            pmb.set_space_bodies(space, pmb.BodyFields.VELOCITY, buffer)
            space.step(1.0)
            positions.clear()
            pmb.get_space_bodies(space, pmb.BodyFields.POSITION, positions)
            np.frombuffer(positions.float_buf())
    return 1e6 * (time.perf_counter() - start) / (steps * episodes)


def whole_step_stages(scenario: Scenario, episodes: int, steps: int) -> dict[str, float]:
    """Microseconds per env-step of Strombom in ``scenario`` with ``episodes`` batched, as
    a whole and per stage: observe (perception + the observation's copies), the policy,
    displacements (dogs' behaviours and sheep forces, one compiled call), physics
    (sub-step plan, pymunk steps, bulk I/O, hard walls) and the rest of ``World.step``
    (decision checks, bookkeeping).  Observe and the policy are timed around their
    calls, displacements and physics by the world's :class:`StageTimes`."""
    from policies import StrombomPolicy

    policy = StrombomPolicy()
    world = World(scenario.replace(max_steps=10 * steps + 100), list(range(episodes)))
    for _ in range(20):
        world.step(policy(world.observe()))
    spent = dict.fromkeys(STAGES, 0.0)
    times = StageTimes()
    begin = time.perf_counter()
    for _ in range(steps):
        start = time.perf_counter()
        observation = world.observe()
        mid = time.perf_counter()
        decision = policy(observation)
        spent["observe"] += mid - start
        spent["policy"] += time.perf_counter() - mid
        world.step(decision, stage_times=times)
    total = time.perf_counter() - begin
    spent["displacements"], spent["physics"] = times.displacements, times.physics
    spent["rest"] = total - sum(spent[s] for s in STAGES if s != "rest")
    env_steps = steps * episodes
    return {"whole_us": 1e6 * total / env_steps} | {
        f"{stage}_us": 1e6 * spent[stage] / env_steps for stage in STAGES
    }


def floor_section(steps: int, repeats: int) -> dict[str, Any]:
    """The whole batched step of the issue's case (N = 20, 64 episodes, noise 1.0) beside
    the bare pymunk floor of the same body count, alternately, best of ``repeats``."""
    scenario = debie2021().replace(actuation_noise=1.0)
    bodies = scenario.n_sheep + scenario.n_dogs
    floor = direct = math.inf
    stages: dict[str, float] = {}
    for _ in range(repeats):
        floor = min(floor, bare_pymunk_floor(FLOOR_EPISODES, bodies, steps))
        direct = min(direct, bare_pymunk_floor(FLOOR_EPISODES, bodies, steps, direct=True))
        run = whole_step_stages(scenario, FLOOR_EPISODES, steps)
        if not stages or run["whole_us"] < stages["whole_us"]:
            stages = run
    return {
        "case": f"debie2021, N = {scenario.n_sheep}, {FLOOR_EPISODES} episodes, "
        "Strombom, noise 1.0",
        "floor_us": floor,
        "floor_direct_us": direct,
        **stages,
        **{f"{key[:-3]}_x_floor": value / floor for key, value in stages.items()},
        "whole_x_floor_direct": stages["whole_us"] / direct,
    }
