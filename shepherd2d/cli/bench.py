"""``python -m shepherd2d bench``: simulation speed, measured side by side in one run.

Figures: env-steps per second (one env-step = one episode advanced by one step,
policy and physics included) for the paper arena single-episode and batched;
the cost per env-step for growing flocks; and a breakdown of one batched step
into physics (pymunk step + bulk I/O), the compiled force kernel, and the
plain-numpy reference of the sheep rule.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .. import reference
from ..obstacles import Obstacle
from ..scenario import Scenario, debie2021
from ..world import World

BATCH = 20


def add_parser(sub: Any) -> None:
    be = sub.add_parser("bench", help="simulation speed (env-steps/s, cost per env-step)")
    be.add_argument("--json", action="store_true")
    be.add_argument("--quick", action="store_true", help="shorter runs (noisier figures)")
    be.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    report = run_bench(quick=args.quick)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(format_report(report))
    return 0


def _best_of(repeats: int, fn: Callable[[], float]) -> float:
    return min(fn() for _ in range(repeats))


def _episode_rate(scenario: Scenario, episodes: int, steps: int, repeats: int) -> float:
    """Env-steps per second of Strombom in ``scenario`` with ``episodes`` batched."""
    from policies import StrombomPolicy

    policy = StrombomPolicy()
    sc = scenario.replace(max_steps=steps)

    def once() -> float:
        world = World(sc, list(range(episodes)))
        start = time.perf_counter()
        while not world.done:
            world.step(policy(world.observe()))
        elapsed = time.perf_counter() - start
        return elapsed / int(world.steps.sum())

    return 1.0 / _best_of(repeats, once)


def _breakdown(scenario: Scenario, episodes: int, steps: int) -> dict[str, float]:
    """Microseconds per env-step of each stage, on a batched world mid-episode."""
    from policies import StrombomPolicy

    world = World(scenario.replace(max_steps=10_000), list(range(episodes)))
    policy = StrombomPolicy()
    for _ in range(50):
        world.step(policy(world.observe()))
    obs = world.observe()
    decision = policy(obs)
    heading = world.heading.copy()
    rng = world.rng.copy()

    def kernel() -> float:
        start = time.perf_counter()
        for _ in range(steps):
            world._perceive(rng)
            world._desired_displacements(decision.behaviour, decision.collect_index, heading, rng)
        return (time.perf_counter() - start) / (steps * episodes)

    def numpy_reference() -> float:
        start = time.perf_counter()
        for _ in range(steps):
            for k in range(episodes):
                reference.sheep_displacement(
                    world.sheep[k], world.dogs[k], heading[k], scenario.model
                )
        return (time.perf_counter() - start) / (steps * episodes)

    saved = world._disp.copy()
    trials = world._trial.copy()

    def physics() -> float:
        world._disp[:] = saved
        start = time.perf_counter()
        for _ in range(steps):
            for io, trial in zip(world._io, trials.tolist(), strict=True):
                io.advance(1, trial)
            world._read_positions(range(episodes))
        return (time.perf_counter() - start) / (steps * episodes)

    return {
        "physics_us": 1e6 * _best_of(3, physics),
        "kernel_us": 1e6 * _best_of(3, kernel),
        "numpy_reference_us": 1e6 * _best_of(3, numpy_reference) if steps else 0.0,
    }


def run_bench(*, quick: bool = False) -> dict[str, Any]:
    """All figures in one run (``quick`` shortens every measurement)."""
    steps = 200 if quick else 1000
    repeats = 2 if quick else 3
    paper = debie2021()
    World(paper.replace(max_steps=2), [0, 1]).step(np.zeros((2, 1), dtype=np.int64))  # compile
    report: dict[str, Any] = {
        "machine": f"{platform.machine()} {platform.python_implementation()} "
        f"{platform.python_version()}",
        "paper_arena_n20": {
            "single_env_steps_per_s": _episode_rate(paper, 1, steps, repeats),
            f"batched{BATCH}_env_steps_per_s": _episode_rate(paper, BATCH, steps, repeats),
        },
        "breakdown_n20_batched_us_per_env_step": _breakdown(paper, BATCH, steps // 4),
        "cost_per_env_step_us": {},
    }
    for n in (10, 20, 50, 150, 500):
        episodes = BATCH if n <= 50 else (8 if n <= 150 else 4)
        n_steps = steps if n <= 50 else steps // 5
        # A goal large enough to hold the flock (2 f_N); the runs end on the budget anyway.
        sized = paper.replace(
            n_sheep=n, goal_radius=max(paper.goal_radius, 2.0 * paper.model.f_n(n))
        )
        rate = _episode_rate(sized, episodes, n_steps, repeats)
        report["cost_per_env_step_us"][str(n)] = {"episodes": episodes, "us": 1e6 / rate}
    report["obstacles"] = _obstacle_costs(steps, repeats)
    report["render"] = bench_render(quick=quick)
    return report


OBSTACLE_MAPS = ("wall_gap", "l_wall", "corridor", "u_trap", "broken_t", "rocks")


def _obstacle_costs(steps: int, repeats: int) -> dict[str, Any]:
    """Per shipped map: the batched step's cost (Strombom) as a multiple of the same
    scenario's with the obstacles taken out -- same paddock, flock, spawn and seeds,
    measured alternately in one run -- with the route on and off; the time to re-plan
    (planner geometry + route); and the whole cost of dropping one of the map's obstacles
    into a batched world (its checks, every episode's space, the re-plan)."""
    from ..dogs import planner_geometry
    from ..route import build_route
    from ..scenario import load_scenario

    out: dict[str, Any] = {}
    for name in OBSTACLE_MAPS:
        scenario = load_scenario(name)
        open_ground = scenario.replace(obstacles=())
        straight = scenario.replace(model=dataclasses.replace(scenario.model, route=False))
        free = on = off = 0.0
        for _ in range(repeats):  # alternate, so that a slow spell hits all three alike
            free = max(free, _episode_rate(open_ground, BATCH, steps, 1))
            on = max(on, _episode_rate(scenario, BATCH, steps, 1))
            off = max(off, _episode_rate(straight, BATCH, steps, 1))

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
            "replan_ms": 1e3 * _best_of(repeats, replan),
            "drop_ms": 1e3 * _best_of(repeats, drop),
        }
    return out


def format_report(report: dict[str, Any]) -> str:
    arena = report["paper_arena_n20"]
    lines = [f"machine: {report['machine']}", "paper arena (debie2021, N = 20, Strombom):"]
    for key, value in arena.items():
        lines.append(f"  {key:<32} {value:>10,.0f}")
    lines.append(f"one batched step of N = 20, per env-step ({BATCH} episodes):")
    for key, value in report["breakdown_n20_batched_us_per_env_step"].items():
        lines.append(f"  {key:<32} {value:>10.2f}")
    lines.append("cost per env-step, batched, whole step (policy + kernels + physics):")
    for n, row in report["cost_per_env_step_us"].items():
        lines.append(
            f"  N = {n:<4} ({row['episodes']:>2} episodes)            {row['us']:>10.1f} us"
        )
    if "obstacles" in report:
        section = report["obstacles"]
        lines.append(
            "obstacles (batched, Strombom): cost per env-step / the same scenario without "
            "its obstacles (route on, route off), that cost, re-plan time, and the time to "
            f"drop an obstacle into a world of {BATCH} episodes:"
        )
        for name, row in section.items():
            if isinstance(row, dict):
                lines.append(
                    f"  {name:<12} {row['cost_vs_obstacle_free']:>6.2f} x "
                    f"{row['cost_route_off_vs_obstacle_free']:>6.2f} x "
                    f"{row['obstacle_free_us']:>7.1f} us "
                    f"{row['replan_ms']:>8.1f} ms {row['drop_ms']:>8.1f} ms"
                )
    for section in ("render",):
        if section in report:
            lines.append(f"{section}:")
            for key, value in report[section].items():
                lines.append(
                    f"  {key:<32} {value:>10,.1f}"
                    if isinstance(value, float)
                    else f"  {key:<32} {value!s:>10}"
                )
    return "\n".join(lines)


def bench_render(quick: bool = False) -> dict[str, Any]:
    """Frames drawn per second at 640x640 (drawing + array copy; no encoding).

    A 2000-step debie2021 episode under Strombom; every step is drawn (every 10th
    with ``quick``).  Only the ``frame()`` calls are timed.
    """
    from policies import StrombomPolicy

    from ..render import Renderer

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

    from ..render import Renderer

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
