"""Soak test: a long run under hostile obstacle drops, checked after every drop and step.

Batched worlds (``--episodes`` each; several dogs, M = 1, 2, 3 in turn; actuation and
perception noise 1.0) run Strombom's dogs, with a random behaviour for a third of the
dogs at a time, while obstacles drop in every 20-80 steps -- circles on bodies, rocks
against the walls where bodies stand, obstacles overlapping the ones already there,
L-shapes and boxes round bodies -- and others are taken out again.  Finished episodes
restart with new seeds.  Right after every drop and after every step, every body of
every episode is checked, on geometry of the soak's own (analytic circles, shapely
polygons), not the world's kernels:

- no position is NaN or infinite;
- every body lies inside the paddock (centre in [r, L - r]^2, to ``TOL``);
- no body centre lies inside an obstacle, and no disc reaches more than ``TOL`` into one;
- no body moves further in one step than the physics allows:
  ``|dp| <= D + 2 max_substep_travel``, where D is the largest displacement the rules
  asked of any body of its episode that step (``World.desired_displacement``): on top of
  that the engine only resolves the contacts of one sub-step, in which two bodies close
  in by at most twice the sub-step travel (docs/MODEL.md, "What a drop does to the
  bodies in its way").  This holds for every step, the ones right after a change of
  sub-step length included: the excess there is also counted apart (``warm_start_kicks``,
  a violation too), since that is where Chipmunk's carried contact impulses used to throw
  bodies metres away before the physics rescaled them to the new sub-step length
  (``shepherd2d/_engine/bulk_io.py``, "warm starts").

It prints the counts and exits 1 on any violation (0 otherwise, 2 on bad arguments)::

    python tools/soak.py --env-steps 1000000 --episodes 32 --seed 0
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shepherd2d.observation import COLLECT, DRIVE, REST, Decision
from shepherd2d.obstacles import CircleObstacle, Obstacle, PolygonObstacle
from shepherd2d.scenario import (
    Scenario,
    ScenarioError,
    batch_problem,
    debie2021,
    strombom2014,
    work_problem,
)
from shepherd2d.world import World

TOL = 1e-6
"""How far (m) a disc may reach into an obstacle or a wall's margin and still pass: the
rounding of the hard-wall projection, which leaves a body exactly its radius off."""
MAX_OBSTACLES_AT_ONCE = 14
"""Obstacles in a world before the soak only takes them out."""


def cases() -> list[tuple[str, Scenario, int]]:
    """The worlds the soak cycles through: (name, scenario, dogs)."""
    noisy = {"actuation_noise": 1.0, "perception_noise": 1.0, "max_steps": 10_000_000}
    return [
        ("debie2021", debie2021().replace(**noisy), 1),
        ("strombom2014", strombom2014().replace(**noisy).with_dogs(2), 2),
        ("debie2021-150m", debie2021().with_paddock(150.0).replace(**noisy).with_dogs(3), 3),
    ]


@dataclass
class Counts:
    """What the soak saw."""

    env_steps: int = 0
    steps: int = 0
    drops: int = 0
    drops_refused: dict[str, int] = field(default_factory=dict)
    removals: int = 0
    bodies_moved_by_drops: int = 0
    nan: int = 0
    outside_paddock: int = 0
    centres_inside: int = 0
    discs_inside: int = 0
    deepest_disc: float = 0.0
    too_far: int = 0
    too_far_after_drop: int = 0
    largest_excess: float = -math.inf
    warm_start_kicks: int = 0
    kicks_after_drop: int = 0
    largest_kick: float = 0.0
    largest_step: float = 0.0
    restarts: int = 0
    refused_changed: int = 0
    kinds: dict[str, int] = field(default_factory=dict)
    inside_after: dict[str, int] = field(default_factory=dict)

    def violations(self) -> int:
        return (
            self.nan
            + self.outside_paddock
            + self.centres_inside
            + self.discs_inside
            + self.too_far
            + self.warm_start_kicks
            + self.refused_changed
        )


def _solid(o: Obstacle) -> Any:
    import shapely

    return None if isinstance(o, CircleObstacle) else shapely.Polygon(o.points)


def check_bodies(world: World, solids: dict[int, Any], counts: Counts, phase: str) -> None:
    """Count NaN positions, bodies outside the paddock, centres and discs inside obstacles."""
    import shapely

    model, size, n = world.scenario.model, world.scenario.paddock_size, world.n_sheep
    pos = world.pos.reshape(-1, 2)
    b_count = world.n_sheep + world.n_dogs
    radii = np.tile(
        np.where(np.arange(b_count) < n, model.sheep_radius, model.dog_radius), (world.n_episodes)
    )
    finite = np.isfinite(pos).all(axis=1)
    counts.nan += int((~finite).sum())
    pos, radii = pos[finite], radii[finite]
    lo, hi = radii - TOL, size - radii + TOL
    counts.outside_paddock += int(
        ((pos[:, 0] < lo) | (pos[:, 0] > hi) | (pos[:, 1] < lo) | (pos[:, 1] > hi)).sum()
    )
    if not world.obstacles:
        return
    centre_in = np.zeros(len(pos), dtype=bool)
    depth = np.full(len(pos), -np.inf)
    for o in world.obstacles:
        if isinstance(o, CircleObstacle):
            d = np.hypot(pos[:, 0] - o.center[0], pos[:, 1] - o.center[1]) - o.radius
            centre_in |= d < 0.0
            depth = np.maximum(depth, radii - d)
        else:
            poly = solids[id(o)]
            x0, y0, x1, y1 = o.bounds()
            near = np.flatnonzero(
                (pos[:, 0] > x0 - radii)
                & (pos[:, 0] < x1 + radii)
                & (pos[:, 1] > y0 - radii)
                & (pos[:, 1] < y1 + radii)
            )
            if len(near) == 0:
                continue
            inside = shapely.contains_xy(poly, pos[near, 0], pos[near, 1])
            d = shapely.distance(poly.exterior, shapely.points(pos[near]))
            d = np.where(inside, -d, d)
            centre_in[near] |= inside
            depth[near] = np.maximum(depth[near], radii[near] - d)
    counts.centres_inside += int(centre_in.sum())
    counts.discs_inside += int(((depth > TOL) & ~centre_in).sum())
    found = int((depth > TOL).sum())
    if found:
        counts.inside_after[phase] = counts.inside_after.get(phase, 0) + found
    counts.deepest_disc = max(counts.deepest_disc, float(depth.max()))


def random_obstacle(world: World, rng: np.random.Generator) -> tuple[str, Obstacle]:
    """One hostile drop aimed at the bodies of a random episode."""
    size = world.scenario.paddock_size
    e = int(rng.integers(world.n_episodes))
    b = int(rng.integers(world.n_sheep + world.n_dogs))
    p = world.pos[e, b].copy()
    kind = str(rng.choice(["on_body", "wall", "overlap", "l_shape", "box"]))
    if kind == "wall":
        # The body nearest a wall, and a rock over it reaching past that wall.
        pos = world.pos[e]
        gaps = np.stack([pos[:, 0], pos[:, 1], size - pos[:, 0], size - pos[:, 1]], axis=1)
        body, side = np.unravel_index(np.argmin(gaps), gaps.shape)
        p = pos[body].copy()
        radius = float(rng.uniform(3.0, 20.0))
        reach = float(rng.uniform(-0.5, 0.9)) * radius
        axis, far = side % 2, side >= 2
        p[axis] = size + reach if far else -reach
        p[1 - axis] += rng.uniform(-radius / 2, radius / 2)
        return kind, CircleObstacle(center=(float(p[0]), float(p[1])), radius=radius)
    if kind == "overlap" and world.obstacles:
        other = world.obstacles[int(rng.integers(len(world.obstacles)))]
        x0, y0, x1, y1 = other.bounds()
        corner = np.array([rng.choice([x0, x1]), rng.choice([y0, y1])])
        p = corner + rng.uniform(-3.0, 3.0, 2)
        radius = float(rng.uniform(3.0, 15.0))
        return kind, CircleObstacle(center=(float(p[0]), float(p[1])), radius=radius)
    angle = float(rng.uniform(0.0, 2.0 * math.pi))
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    if kind == "l_shape":
        a, c = rng.uniform(15.0, 60.0, 2)
        t = float(rng.uniform(4.5, 12.0))
        shape = np.array([[0, 0], [a, 0], [a, t], [t, t], [t, c], [0, c]], dtype=float)
        shape -= shape[3] * rng.uniform(0.3, 1.0)  # the inner corner near the body
        pts = p + shape @ rot.T
        return kind, PolygonObstacle(points=tuple(map(tuple, pts)))
    if kind == "box":
        w, h = rng.uniform(4.5, 40.0, 2)
        shape = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
        pts = p + rng.uniform(-2.0, 2.0, 2) + shape @ rot.T
        return kind, PolygonObstacle(points=tuple(map(tuple, pts)))
    radius = float(rng.uniform(2.0, 25.0))
    p = p + rng.uniform(-2.0, 2.0, 2)
    return "on_body", CircleObstacle(center=(float(p[0]), float(p[1])), radius=radius)


def _decision(world: World, obs: Any, wild: np.ndarray, rng: np.random.Generator) -> Decision:
    """Strombom's switch, with the ``wild`` dogs doing a random behaviour instead."""
    behaviour = np.where(obs.d_far_gcm > obs.f_n, COLLECT, DRIVE)
    if wild.any():
        behaviour = np.where(wild, rng.integers(0, REST + 1, behaviour.shape), behaviour)
    return Decision(behaviour=behaviour, collect_index=obs.furthest)


def run_case(scenario: Scenario, episodes: int, steps: int, seed: int, counts: Counts) -> None:
    """``steps`` steps of one batched world under hostile drops, every check counted."""
    rng = np.random.default_rng(seed)
    world = World(scenario, [seed * 1000 + k for k in range(episodes)])
    solids: dict[int, Any] = {}
    next_seed = seed * 1000 + episodes
    next_event = int(rng.integers(20, 81))
    wild = np.zeros((episodes, world.n_dogs), dtype=bool)
    travel = scenario.model.max_substep_travel
    slack = 2.0 * travel
    substeps = np.ones(episodes, dtype=np.int64)  # the last step's, per episode
    fell_before = np.zeros(episodes, dtype=bool)  # and whether it took fewer than the one before
    dropped = False
    for t in range(steps):
        if t == next_event:
            next_event += int(rng.integers(20, 81))
            if world.obstacles and (
                len(world.obstacles) >= MAX_OBSTACLES_AT_ONCE or rng.random() < 0.3
            ):
                gone = world.obstacles[int(rng.integers(len(world.obstacles)))]
                world.remove_obstacle(gone)
                solids.pop(id(gone), None)
                counts.removals += 1
            else:
                kind, obstacle = random_obstacle(world, rng)
                counts.kinds[kind] = counts.kinds.get(kind, 0) + 1
                before, present = world.pos.copy(), len(world.obstacles)
                try:
                    world.add_obstacle(obstacle)
                except ScenarioError as exc:
                    reason = f"{exc.field}: {exc.message.split(' (')[0].split(',')[0][:60]}"
                    counts.drops_refused[reason] = counts.drops_refused.get(reason, 0) + 1
                    changed = len(world.obstacles) != present
                    if changed or not np.array_equal(before, world.pos, equal_nan=True):
                        counts.refused_changed += 1
                else:
                    solids[id(obstacle)] = _solid(obstacle)
                    dropped = True
                    counts.drops += 1
                    counts.bodies_moved_by_drops += int(
                        (np.abs(world.pos - before).max(axis=2) > 0).sum()
                    )
                check_bodies(world, solids, counts, "drop")
        if t % 100 == 0:
            wild = rng.random(wild.shape) < 1.0 / 3.0
        obs = world.observe()
        running = world.active.copy()
        before = world.pos.copy()
        world.step(_decision(world, obs, wild, rng))
        counts.steps += 1
        counts.env_steps += int(running.sum())
        check_bodies(world, solids, counts, "step")
        moved = np.linalg.norm(world.pos - before, axis=2)[running]
        asked = np.linalg.norm(world.desired_displacement, axis=2)[running].max(axis=1)
        if moved.size:
            # The sub-steps each episode took (as physics.plan_substeps counts them).
            now = np.maximum(1, np.ceil(asked / travel - 1e-12)).astype(np.int64)
            fell_now = now < substeps[running]
            fell = fell_now | fell_before[running]  # the impulses carry over one step more
            fell_before[running] = fell_now
            substeps[running] = now
            excess = moved - asked[:, None]
            over = excess > slack
            counts.too_far += int(over[~fell].sum())
            counts.too_far_after_drop += int(over[~fell].sum()) if dropped else 0
            counts.warm_start_kicks += int(over[fell].sum())
            counts.kicks_after_drop += int(over[fell].sum()) if dropped else 0
            if fell.any():
                counts.largest_kick = max(counts.largest_kick, float(excess[fell].max()))
            if (~fell).any():
                counts.largest_excess = max(counts.largest_excess, float(excess[~fell].max()))
            counts.largest_step = max(counts.largest_step, float(moved.max()))
        dropped = False
        done = np.flatnonzero(~world.active)
        if len(done):
            seeds = list(range(next_seed, next_seed + len(done)))
            next_seed += len(done)
            world.restart_episodes([int(e) for e in done], seeds)
            substeps[done] = 0  # a fresh space carries no contact impulses over
            fell_before[done] = False
            counts.restarts += len(done)


def soak(env_steps: int, episodes: int, seed: int) -> Counts:
    """At least ``env_steps`` env-steps spread over :func:`cases`, ``episodes`` a world."""
    counts = Counts()
    all_cases = cases()
    steps = max(1, math.ceil(env_steps / (episodes * len(all_cases))))
    for i, (_, scenario, _) in enumerate(all_cases):
        run_case(scenario, episodes, steps, seed * len(all_cases) + i, counts)
    return counts


def _count(low: int) -> Any:
    def read(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not low <= value <= 10**9:
            raise argparse.ArgumentTypeError(f"must lie in [{low}, 1e9], got {value}")
        return value

    return read


def size_problem(env_steps: int, episodes: int) -> str | None:
    """Why the soak's worlds could not be held or its work not done (one phrase), known
    before anything runs: each case's batch of ``episodes`` (:func:`batch_problem`) and
    the whole work in body-steps (:func:`work_problem`)."""
    all_cases = cases()
    steps = max(1, math.ceil(env_steps / (episodes * len(all_cases))))
    total = 0
    for name, scenario, _ in all_cases:
        problem = batch_problem(episodes, scenario.n_sheep, scenario.n_dogs)
        if problem is not None:
            return f"--episodes {episodes} ({name}): {problem}"
        total += episodes * steps * (scenario.n_sheep + scenario.n_dogs)
    problem = work_problem(total)
    return None if problem is None else f"--env-steps {env_steps} --episodes {episodes}: {problem}"


def main(argv: list[str] | None = None) -> int:
    """The soak's counts; exit 1 on a violation, 2 on bad arguments (one line), 0 when a
    reader of its output leaves early."""
    from evolve.cli.common import run_tool

    return run_tool("soak", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    from shepherd2d.cli.common import OneLineParser

    parser = OneLineParser(prog="soak", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env-steps", type=_count(1), default=1_000_000, help="default 1e6")
    parser.add_argument("--episodes", type=_count(1), default=32, help="per world (default 32)")
    parser.add_argument("--seed", type=_count(0), default=0, help="default 0")
    args = parser.parse_args(argv)
    problem = size_problem(args.env_steps, args.episodes)
    if problem is not None:
        print(f"soak: {problem}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    counts = soak(args.env_steps, args.episodes, args.seed)
    elapsed = time.perf_counter() - start
    for key, value in vars(counts).items():
        print(f"{key:<24} {value}")
    print(f"{'seconds':<24} {elapsed:.1f}")
    print(f"{'us_per_env_step':<24} {1e6 * elapsed / max(counts.env_steps, 1):.1f}")
    bad = counts.violations()
    print(f"{'violations':<24} {bad}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
