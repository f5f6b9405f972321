"""Run batches of episodes under a policy, optionally recording a trace.

Whatever drives a :class:`World` with a policy calls :func:`bind_policy` first, so a
policy that reads the simulator's true state (``lookahead``) gets the world it drives.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .metrics import EpisodeMetrics
from .observation import Policy
from .scenario import Scenario
from .world import World


@dataclass
class Trace:
    """Trajectory of one episode: positions at every step and the behaviours taken."""

    sheep: np.ndarray
    """(T+1, N, 2)"""
    dog: np.ndarray
    """(T+1, M, 2)"""
    behaviour: np.ndarray
    """(T, M)"""


def bind_policy(policy: Policy, world: World) -> None:
    """Hand ``world`` to ``policy`` if it asks for it (an optional ``bind(world)``
    method, see :class:`~.observation.Policy`); every other policy is left as it is.

    Called by everything that steps a world under a policy (:func:`run_world`, the
    renderer, ``play``) before the first step, and again whenever the policy is to drive
    another world."""
    bind = getattr(policy, "bind", None)
    if bind is not None:
        bind(world)


def run_world(
    world: World,
    policy: Policy,
    *,
    trace_episode: int | None = None,
    on_step: Callable[[World], None] | None = None,
) -> Trace | None:
    """Step ``world`` under ``policy`` until every episode has ended (the policy is bound
    to it first, :func:`bind_policy`)."""
    bind_policy(policy, world)
    sheep, dog, behaviour = [], [], []
    if trace_episode is not None:
        sheep.append(world.sheep[trace_episode].copy())
        dog.append(world.dogs[trace_episode].copy())
    while not world.done:
        was_active = trace_episode is not None and bool(world.active[trace_episode])
        world.step(policy(world.observe()))
        if was_active:
            sheep.append(world.sheep[trace_episode].copy())
            dog.append(world.dogs[trace_episode].copy())
            behaviour.append(world.behaviour[trace_episode].copy())
        if on_step is not None:
            on_step(world)
    if trace_episode is None:
        return None
    return Trace(
        sheep=np.asarray(sheep),
        dog=np.asarray(dog),
        behaviour=np.asarray(behaviour, dtype=np.int64).reshape(-1, world.n_dogs),
    )


def run_episodes(
    scenario: Scenario, policy: Policy, seeds: Sequence[int], *, trace: bool = False
) -> tuple[list[EpisodeMetrics], Trace | None]:
    """Run one episode per seed, all batched in one world."""
    world = World(scenario, seeds)
    recorded = run_world(world, policy, trace_episode=0 if trace else None)
    return world.metrics(), recorded


def start_bound_steps(scenario: Scenario, seeds: Sequence[int]) -> list[int]:
    """The kinematic bound (:data:`.metrics.EpisodeMetrics.bound_steps`) of each seed's
    start, without running anything: the bound depends only on the scenario and the seed
    (the world's spawn), so this is exactly what the episodes report."""
    return World(scenario, seeds).bound_steps.tolist()
