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
import math
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .. import physics, reference
from ..fileio import OutputError, atomic_path, check_writable_file
from ..obstacles import Obstacle
from ..scenario import Scenario, debie2021
from ..world import World

BATCH = 20


def add_parser(sub: Any) -> None:
    be = sub.add_parser("bench", help="simulation speed (env-steps/s, cost per env-step)")
    be.add_argument("--json", action="store_true")
    be.add_argument("--quick", action="store_true", help="shorter runs (noisier figures)")
    be.add_argument(
        "--plot",
        type=Path,
        metavar="PNG",
        help="also draw the cost per step against N (log-log, with the linear reference)",
    )
    be.add_argument(
        "--io", action="store_true", help="only compare the fast and public physics I/O paths"
    )
    be.add_argument(
        "--index",
        action="store_true",
        help="only compare pymunk's tree and spatial hash on 10,000 sheep",
    )
    be.add_argument(
        "--vector",
        action="store_true",
        help="only the vector env against SyncVectorEnv (K = 64) and the team costs",
    )
    be.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    if args.plot is not None:  # every output is checked before anything runs
        if args.plot.suffix != ".png":
            raise OutputError(f"{args.plot}: --plot must name a .png file")
        check_writable_file(args.plot)
    if args.index:
        index = compare_spatial_index(repeats=1 if args.quick else 3)
        if args.json:
            print(json.dumps(index, indent=1))
        else:
            print(f"physics per step, one episode of N = {index['n_sheep']} (for_flock):")
            for name, ms in index["physics_ms_per_step"].items():
                print(f"  {name:<32} {ms:>10.2f} ms")
        return 0
    if args.vector:
        repeats = 2 if args.quick else 5
        report = {
            "vector_env": vector_env_costs(VECTOR_K, 60 if args.quick else 300, repeats),
            "teams": team_costs(40 if args.quick else 200, repeats),
        }
        print(json.dumps(report, indent=1) if args.json else format_report(report))
        return 0
    if args.io:
        io_report = compare_io_paths(repeats=2 if args.quick else 7)
        print(json.dumps(io_report, indent=1) if args.json else format_io_report(io_report))
        return 0
    report = run_bench(quick=args.quick)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(format_report(report))
    if args.plot is not None:
        plot_scaling(report, args.plot)
    return 0


def plot_scaling(report: dict[str, Any], path: Path) -> None:
    """Cost per step against flock size on log-log axes, beside the line through N = 500
    with slope 1 (cost proportional to N)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = report["scaling"]
    sizes = np.array([int(n) for n in rows])
    ms = np.array([rows[n]["ms_per_step"] for n in rows])
    anchor = ms[list(sizes).index(500)] if 500 in sizes else ms[-1]
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    ax.loglog(sizes, ms, "o-", label="one episode, Strombom")
    ax.loglog(sizes, anchor * sizes / 500.0, "--", color="grey", label="linear in N (through 500)")
    ax.set(xlabel="sheep N (paddock grown with N: Scenario.for_flock)", ylabel="ms per step")
    ax.set_title(report["machine"], fontsize=9)
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def _best_of(repeats: int, fn: Callable[[], float]) -> float:
    return min(fn() for _ in range(repeats))


def _episode_rate(
    scenario: Scenario, episodes: int, steps: int, repeats: int, policy: Any = None
) -> float:
    """Env-steps per second of ``policy`` (default Strombom) in ``scenario`` with
    ``episodes`` batched."""
    from policies import StrombomPolicy

    policy = StrombomPolicy() if policy is None else policy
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
    behaviour, collect_index, drive_angle = world._checked_decision(decision)

    def kernel() -> float:
        start = time.perf_counter()
        for _ in range(steps):
            world._perceive(rng)
            world._desired_displacements(behaviour, collect_index, drive_angle, heading, rng)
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


FLOOR_EPISODES = 64
"""Episodes of the whole-step measurement and of the bare pymunk floor beside it."""


def bare_pymunk_floor(episodes: int, bodies: int, steps: int, *, direct: bool = False) -> float:
    """Microseconds per env-step of the least any pymunk-based step can cost: per episode
    a plain ``pymunk.Space`` of ``bodies`` circles (no walls, no contacts), velocities
    set in bulk, one step, positions read in bulk -- through pymunk's public batch API
    and ``Space.step``, or (``direct``) through the simulator's own direct calls of the
    same C functions (:class:`~shepherd2d.physics.SpaceIO`), the stricter floor."""
    import pymunk
    import pymunk.batch as pmb

    from ..physics import SpaceIO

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
        items.append((space, buffer, pmb.Buffer(), SpaceIO(space, velocities), velocities))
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


STAGES = ("observe", "policy", "displacements", "physics", "rest")


def _timed(fn: Callable[..., Any], spent: dict[str, float], key: str) -> Callable[..., Any]:
    """``fn`` that adds the seconds of each call to ``spent[key]`` (to wrap a stage of a
    world's step in place)."""

    def run(*args: Any) -> Any:
        start = time.perf_counter()
        out = fn(*args)
        spent[key] += time.perf_counter() - start
        return out

    return run


def whole_step_stages(scenario: Scenario, episodes: int, steps: int) -> dict[str, float]:
    """Microseconds per env-step of Strombom in ``scenario`` with ``episodes`` batched, as
    a whole and per stage: observe (perception + the observation's copies), the policy,
    displacements (dogs' behaviours and sheep forces, one compiled call), physics
    (sub-step plan, pymunk steps, bulk I/O, hard walls) and the rest of ``World.step``
    (decision checks, bookkeeping).  Each stage is timed around its call."""
    from policies import StrombomPolicy

    policy = StrombomPolicy()
    world = World(scenario.replace(max_steps=10 * steps + 100), list(range(episodes)))
    for _ in range(20):
        world.step(policy(world.observe()))
    spent = dict.fromkeys(STAGES, 0.0)
    world._desired_displacements = _timed(world._desired_displacements, spent, "displacements")  # type: ignore[method-assign]
    world._physics_step = _timed(world._physics_step, spent, "physics")  # type: ignore[method-assign]
    begin = time.perf_counter()
    for _ in range(steps):
        start = time.perf_counter()
        observation = world.observe()
        mid = time.perf_counter()
        decision = policy(observation)
        spent["observe"] += mid - start
        spent["policy"] += time.perf_counter() - mid
        world.step(decision)
    total = time.perf_counter() - begin
    spent["rest"] = total - sum(spent[s] for s in STAGES if s != "rest")
    env_steps = steps * episodes
    return {"whole_us": 1e6 * total / env_steps} | {
        f"{stage}_us": 1e6 * spent[stage] / env_steps for stage in STAGES
    }


def _floor_section(steps: int, repeats: int) -> dict[str, Any]:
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


SCALING_SIZES = (20, 50, 150, 500, 2000, 5000, 10_000)
"""Flock sizes of the scaling measurement (one episode, the paddock grown with N)."""


def scaling(sizes: tuple[int, ...], steps: int) -> dict[str, Any]:
    """Cost per step of one episode (Strombom) for each flock size, and per sheep-step."""
    from policies import StrombomPolicy

    policy = StrombomPolicy()
    out: dict[str, Any] = {}
    for n in sizes:
        world = World(debie2021().for_flock(n).replace(max_steps=10 * steps + 10), [0])
        world.step(policy(world.observe()))
        n_steps = max(5, steps * 20 // max(n, 20))
        start = time.perf_counter()
        for _ in range(n_steps):
            world.step(policy(world.observe()))
        ms = 1e3 * (time.perf_counter() - start) / n_steps
        out[str(n)] = {
            "paddock_m": world.scenario.paddock_size,
            "ms_per_step": ms,
            "us_per_sheep_step": 1e3 * ms / n,
        }
    return out


def compare_io_paths(episodes: int = BATCH, steps: int = 500, repeats: int = 7) -> dict[str, Any]:
    """Env-steps per second of batched debie2021 (Strombom) on the fast physics I/O path
    and on the public pymunk API, measured alternately in one run (so that a slow spell
    hits both alike): what a pymunk release outside ``VERIFIED_PYMUNK`` costs."""
    report: dict[str, Any] = {"physics_io": physics.io_path(), "episodes": episodes, "steps": steps}
    if not physics.FAST:  # the fast path is not allowed here: nothing to compare with
        return report
    paper = debie2021()
    World(paper.replace(max_steps=2), [0, 1]).step(np.zeros((2, 1), dtype=np.int64))  # compile
    fast = public = 0.0
    saved = physics.FAST
    try:
        for _ in range(repeats):
            physics.FAST = True
            fast = max(fast, _episode_rate(paper, episodes, steps, 1))
            physics.FAST = False
            public = max(public, _episode_rate(paper, episodes, steps, 1))
    finally:
        physics.FAST = saved
    report.update(fast_env_steps_per_s=fast, public_env_steps_per_s=public, ratio=fast / public)
    return report


def format_io_report(report: dict[str, Any]) -> str:
    lines = [f"physics I/O: {report['physics_io']}"]
    if "ratio" in report:
        lines += [
            f"batched debie2021 (Strombom), {report['episodes']} episodes x "
            f"{report['steps']} steps, env-steps/s:",
            f"  {'fast path':<32} {report['fast_env_steps_per_s']:>10,.0f}",
            f"  {'public pymunk.batch API':<32} {report['public_env_steps_per_s']:>10,.0f}",
            f"  {'fast / public':<32} {report['ratio']:>10.2f}",
        ]
    return "\n".join(lines)


def compare_spatial_index(
    n_sheep: int = 10_000, steps: int = 10, repeats: int = 3, cells: tuple[float, ...] = (1.0, 2.0)
) -> dict[str, Any]:
    """Milliseconds of the physics stage per step of one ``for_flock(n_sheep)`` episode
    under Strombom with pymunk's default bounding-box tree and with its spatial hash of
    each cell size (``Space.use_spatial_hash``), alternately, best of ``repeats``: why the
    simulator keeps the tree."""
    from policies import StrombomPolicy

    policy = StrombomPolicy()
    scenario = debie2021().for_flock(n_sheep).replace(max_steps=100 * steps)
    names = ["tree", *(f"hash_{c:g}m" for c in cells)]
    best = dict.fromkeys(names, math.inf)
    for _ in range(repeats):
        for name, cell in zip(names, (None, *cells), strict=True):
            world = World(scenario, [0])
            if cell is not None:
                for episode in world._episodes:
                    episode.space.use_spatial_hash(cell, 4 * n_sheep)
            world.step(policy(world.observe()))
            spent = {"physics": 0.0}
            world._physics_step = _timed(world._physics_step, spent, "physics")  # type: ignore[method-assign]
            for _ in range(steps):
                world.step(policy(world.observe()))
            best[name] = min(best[name], 1e3 * spent["physics"] / steps)
    return {"n_sheep": n_sheep, "physics_ms_per_step": best}


def run_bench(*, quick: bool = False) -> dict[str, Any]:
    """All figures in one run (``quick`` shortens every measurement)."""
    steps = 200 if quick else 1000
    repeats = 2 if quick else 3
    paper = debie2021()
    World(paper.replace(max_steps=2), [0, 1]).step(np.zeros((2, 1), dtype=np.int64))  # compile
    report: dict[str, Any] = {
        "machine": f"{platform.machine()} {platform.python_implementation()} "
        f"{platform.python_version()}",
        "physics_io": physics.io_path(),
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
    report["floor"] = _floor_section(steps // 2, repeats)
    report["scaling"] = scaling(SCALING_SIZES, 20 if quick else 60)
    sizes = report["scaling"]
    report["scaling_ratio_10000_vs_500"] = (
        sizes["10000"]["us_per_sheep_step"] / sizes["500"]["us_per_sheep_step"]
    )
    report["obstacles"] = _obstacle_costs(steps, repeats)
    report["vector_env"] = vector_env_costs(VECTOR_K, 60 if quick else 300, repeats)
    report["teams"] = team_costs(steps // 5, repeats)
    report["render"] = bench_render(quick=quick)
    report["render_10000"] = bench_render_large(quick=quick)
    return report


OBSTACLE_MAPS = ("wall_gap", "l_wall", "corridor", "u_trap", "broken_t", "rocks")
VECTOR_K = 64
"""Sub-environments in the vector-env comparison (the issue's case)."""


def vector_env_costs(k: int, steps: int, repeats: int) -> dict[str, Any]:
    """Microseconds per env-step of :class:`ShepherdVectorEnv` (one batched world) and of
    Gymnasium's ``SyncVectorEnv`` over K :class:`ShepherdEnv`, the same seeded actions,
    alternating runs; the best of ``repeats`` each."""
    from gymnasium.vector import SyncVectorEnv

    from ..envs.single import ShepherdEnv
    from ..envs.vector import ShepherdVectorEnv

    actions = np.random.default_rng(0).integers(0, 2, size=(steps, k))

    def timed(make: Callable[[], Any]) -> float:
        env = make()
        env.reset(seed=0)
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        spent = time.perf_counter() - start
        env.close()
        return spent / (steps * k)

    def batched() -> Any:
        return ShepherdVectorEnv(k)

    def sync() -> Any:
        return SyncVectorEnv([ShepherdEnv for _ in range(k)])

    vec, syn = [], []
    for _ in range(repeats):
        vec.append(timed(batched))
        syn.append(timed(sync))
    return {
        "num_envs": k,
        "vector_env_us": 1e6 * min(vec),
        "sync_vector_env_us": 1e6 * min(syn),
        "speedup": min(syn) / min(vec),
    }


def team_costs(steps: int, repeats: int) -> dict[str, Any]:
    """Microseconds per env-step of ``coordinated`` teams (M dogs, N = 150, 8 episodes)."""
    from policies import CoordinatedPolicy

    out: dict[str, Any] = {}
    base = debie2021().for_flock(150)
    for m in (1, 4):
        rate = _episode_rate(base.with_dogs(m), 8, steps, repeats, CoordinatedPolicy())
        out[f"m{m}_n150_us"] = 1e6 / rate
    out["m4_vs_m1"] = out["m4_n150_us"] / out["m1_n150_us"]
    return out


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
    lines: list[str] = []
    if "paper_arena_n20" in report:
        lines += [
            f"machine: {report['machine']}",
            f"physics I/O: {report['physics_io']}",
            "paper arena (debie2021, N = 20, Strombom):",
        ]
        for key, value in report["paper_arena_n20"].items():
            lines.append(f"  {key:<32} {value:>10,.0f}")
        lines.append(f"one batched step of N = 20, per env-step ({BATCH} episodes):")
        for key, value in report["breakdown_n20_batched_us_per_env_step"].items():
            lines.append(f"  {key:<32} {value:>10.2f}")
        lines.append("cost per env-step, batched, whole step (policy + kernels + physics):")
        for n, row in report["cost_per_env_step_us"].items():
            lines.append(
                f"  N = {n:<4} ({row['episodes']:>2} episodes)            {row['us']:>10.1f} us"
            )
    if "floor" in report:
        floor = report["floor"]
        lines.append(
            f"whole batched step vs the bare pymunk floor ({floor['case']}), per env-step:"
        )
        lines.append(f"  {'bare pymunk loop (floor)':<32} {floor['floor_us']:>10.2f} us")
        lines.append(
            f"  {'  the same, direct C calls':<32} {floor['floor_direct_us']:>10.2f} us "
            f"(whole step {floor['whole_x_floor_direct']:.2f} x this)"
        )
        for key in ("whole", *STAGES):
            times = floor[key + "_x_floor"]
            lines.append(f"  {key:<32} {floor[key + '_us']:>10.2f} us {times:>6.2f} x floor")
    if "scaling" in report:
        lines.append("one episode, debie2021().for_flock(N), Strombom:")
        for n, row in report["scaling"].items():
            lines.append(
                f"  N = {n:<6} (L = {row['paddock_m']:>6.0f} m) {row['ms_per_step']:>9.3f} ms/step "
                f"{row['us_per_sheep_step']:>6.2f} us/sheep-step"
            )
        lines.append(
            f"  per sheep-step, N = 10000 / N = 500: {report['scaling_ratio_10000_vs_500']:.2f} x"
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
    if "vector_env" in report:
        v = report["vector_env"]
        lines.append(
            f"vector env, K = {v['num_envs']} (debie2021, random actions), per env-step: "
            f"ShepherdVectorEnv {v['vector_env_us']:.1f} us, SyncVectorEnv "
            f"{v['sync_vector_env_us']:.1f} us: {v['speedup']:.1f} x"
        )
    if "teams" in report:
        t = report["teams"]
        lines.append(
            f"coordinated team, N = 150, 8 episodes, per env-step: M = 1 {t['m1_n150_us']:.1f} "
            f"us, M = 4 {t['m4_n150_us']:.1f} us ({t['m4_vs_m1']:.2f} x)"
        )
    for section in ("render", "render_10000"):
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
