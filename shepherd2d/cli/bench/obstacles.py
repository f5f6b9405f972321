"""What the shipped obstacle maps cost: the step beside the same scenario without its
obstacles (route on and off), the re-plan, and dropping an obstacle into a world."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from ...obstacles import Obstacle
from ...planner import planner_geometry
from ...route import build_route
from ...scenario import Scenario, load_scenario
from ...world import World
from .timing import BATCH, best_of, episode_rate

OBSTACLE_MAPS = ("wall_gap", "l_wall", "corridor", "u_trap", "broken_t", "rocks")
"""The shipped maps (``shepherd2d/scenarios``), in the report's order."""


def obstacle_costs(steps: int, repeats: int) -> dict[str, Any]:
    """Per shipped map: the batched step's cost (Strombom) as a multiple of the same
    scenario's with the obstacles taken out -- same paddock, flock, spawn and seeds,
    measured alternately in one run -- with the route on and off; the time to re-plan
    (planner geometry + route); and the whole cost of dropping one of the map's obstacles
    into a batched world (its checks, every episode's space, the re-plan)."""
    out: dict[str, Any] = {}
    for name in OBSTACLE_MAPS:
        scenario = load_scenario(name)
        open_ground = scenario.replace(obstacles=())
        straight = scenario.replace(model=dataclasses.replace(scenario.model, route=False))
        free = on = off = 0.0
        for _ in range(repeats):  # alternate, so that a slow spell hits all three alike
            free = max(free, episode_rate(open_ground, BATCH, steps, 1))
            on = max(on, episode_rate(scenario, BATCH, steps, 1))
            off = max(off, episode_rate(straight, BATCH, steps, 1))

        def replan(scenario: Scenario = scenario) -> float:
            start = time.perf_counter()
            build_route(planner_geometry(list(scenario.obstacles), scenario), scenario)
            return time.perf_counter() - start

        world = World(scenario, list(range(BATCH)))
        rock = world.obstacles[0]

        def drop(world: World = world, rock: Obstacle = rock) -> float:
            """What a user's drop costs: the checks, every episode's space, the re-plan."""
            world.remove_obstacle(rock)
            start = time.perf_counter()
            world.add_obstacle(rock)
            return time.perf_counter() - start

        out[name] = {
            "obstacle_free_us": 1e6 / free,
            "cost_vs_obstacle_free": free / on,
            "cost_route_off_vs_obstacle_free": free / off,
            "replan_ms": 1e3 * best_of(repeats, replan),
            "drop_ms": 1e3 * best_of(repeats, drop),
        }
    return out
