"""Validation: whether a scenario is possible, and the geometry checks behind it.

:func:`validate` refuses the first impossible or inconsistent field with a
:class:`ScenarioError`; the obstacle checks (:func:`check_obstacle`, :func:`goal_room`,
:func:`cut_off`, :func:`too_narrow`) serve it and a world that gains obstacles later.
The outlines are judged with shapely (GEOS); the per-step geometry stays in the kernels.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..obstacles import MIN_OBSTACLE_SIZE, CircleObstacle, Obstacle, thinner_than
from .fields import (
    KIND_OF_ATTR,
    MAX_STEPS,
    SCENARIO_FIELDS,
    Point,
    ScenarioError,
    range_problem,
    read_field,
)

if TYPE_CHECKING:
    from .data import Scenario

__all__ = [
    "MAX_OBSTACLES",
    "MAX_STEPS",
    "OBSTACLE_MARGIN",
    "check_fields",
    "check_obstacle",
    "cut_off",
    "goal_room",
    "too_narrow",
    "validate",
]

OBSTACLE_MARGIN = 1.0
"""How far beyond the walls an obstacle may reach, in paddock sides L: every part of it
lies in [-L, 2L]^2.  A part outside the walls touches no body, but an obstacle may stand
partly outside (a wall through a side, a big disc whose edge is a curved wall); farther
out its numbers would only be a mistake (1e308 overflows the geometry library)."""

MAX_OBSTACLES = 2000
"""Most obstacles a scenario (or a world, counting those added later) may hold.  Building
the planner's geometry and the flock's route costs about O(P log P) in the obstacle
count P (``python -m shepherd2d bench`` reports 10, 100 and 1000 rocks), and each step's
obstacle tests grow with it: past a few thousand, a world takes seconds to build and
every drop seconds to re-plan."""


def _free_fraction(
    scenario: Scenario,
    lo: np.ndarray,
    hi: np.ndarray,
    keep: Any = None,
    samples: int = 64,
    *,
    obstacles: Sequence[Obstacle] | None = None,
) -> tuple[float, float]:
    """Area of the box [lo, hi] not covered by obstacles (and satisfying ``keep``)."""
    xs = np.linspace(lo[0], hi[0], samples)
    ys = np.linspace(lo[1], hi[1], samples)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    mask = np.ones(len(grid), dtype=bool) if keep is None else keep(grid)
    margin = scenario.model.sheep_radius
    if obstacles is None:
        obstacles = [o for o in scenario.obstacles if o.appear_at == 0]
    for obstacle in obstacles:
        # Only points still free and within the margin of the obstacle's box can be
        # covered by it: a drop mid-episode tests tens of points, not thousands.
        x0, y0, x1, y1 = obstacle.bounds()
        near = (
            mask
            & (grid[:, 0] >= x0 - margin)
            & (grid[:, 0] <= x1 + margin)
            & (grid[:, 1] >= y0 - margin)
            & (grid[:, 1] <= y1 + margin)
        )
        for i in np.flatnonzero(near):
            if obstacle.contains(grid[i], margin):
                mask[i] = False
    area = float(np.prod(np.maximum(hi - lo, 0.0)))
    return float(mask.mean()), area


def check_obstacle(obstacle: Obstacle, scenario: Scenario, *, source: str, where: str) -> None:
    """Refuse an obstacle the scenario cannot hold (too thin, outside the paddock, on the
    goal, on a dog's start); the same rules for files and for obstacles added later."""

    def fail(name: str, message: str) -> None:
        raise ScenarioError(source, name, message)

    size = scenario.paddock_size
    if obstacle.appear_at < 0:
        fail(f"{where}.appear_at", "must be >= 0")
    x0, y0, x1, y1 = obstacle.bounds()
    reach = OBSTACLE_MARGIN * size
    if min(x0, y0) < -reach or max(x1, y1) > size + reach:  # first: the checks below use GEOS
        fail(
            where,
            f"spans [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}], beyond [{-reach:g}, {size + reach:g}]^2 "
            "(an obstacle may reach at most one paddock side past the walls)",
        )
    if isinstance(obstacle, CircleObstacle):
        if 2.0 * obstacle.radius < MIN_OBSTACLE_SIZE:
            fail(
                f"{where}.radius",
                f"must be at least {MIN_OBSTACLE_SIZE / 2} m, got {obstacle.radius}",
            )
    elif thinner_than(obstacle.points, MIN_OBSTACLE_SIZE):
        fail(f"{where}.points", f"polygon is thinner than {MIN_OBSTACLE_SIZE} m somewhere")
    if x1 < 0 or y1 < 0 or x0 > size or y0 > size:
        fail(where, "lies entirely outside the paddock")
    if obstacle.contains(np.asarray(scenario.goal)):
        fail(where, "covers the goal position")
    if obstacle.appear_at == 0:
        for j, start in enumerate(scenario.dog_start):
            if obstacle.contains(np.asarray(start), scenario.model.dog_radius):
                fail(f"dogs.start[{j}]", f"lies inside {where}")


def goal_room(scenario: Scenario, obstacles: Sequence[Obstacle]) -> tuple[float, float]:
    """Free area of the goal region with ``obstacles`` in place, and what the flock needs."""
    need = scenario.n_sheep * math.pi * (scenario.model.r_a / 2.0) ** 2
    goal = np.asarray(scenario.goal)
    r, size = scenario.goal_radius, scenario.paddock_size
    glo, ghi = np.clip(goal - r, 0.0, size), np.clip(goal + r, 0.0, size)
    fraction, area = _free_fraction(
        scenario,
        glo,
        ghi,
        keep=lambda g: np.linalg.norm(g - goal, axis=1) <= r,
        obstacles=obstacles,
    )
    return fraction * area, need


def _solid(obstacle: Obstacle) -> Any:
    from shapely.geometry import Point as ShapelyPoint
    from shapely.geometry import Polygon as ShapelyPolygon

    if isinstance(obstacle, CircleObstacle):
        return ShapelyPoint(obstacle.center).buffer(obstacle.radius, quad_segs=16)
    return ShapelyPolygon(obstacle.points)


def _free_parts(
    scenario: Scenario, obstacles: Sequence[Obstacle], clear: float, inset: float
) -> list[Any]:
    """The connected parts of the paddock (shrunk by ``inset`` from the walls) that stay
    at least ``clear`` off every obstacle (shapely polygons)."""
    from shapely.geometry import box
    from shapely.ops import unary_union

    size = scenario.paddock_size
    blocked = unary_union([_solid(o) for o in obstacles]).buffer(clear, quad_segs=4)
    free = box(inset, inset, size - inset, size - inset).difference(blocked)
    return list(getattr(free, "geoms", [free]))


def _goal_disc(scenario: Scenario) -> Any:
    from shapely.geometry import Point as ShapelyPoint

    return ShapelyPoint(scenario.goal).buffer(scenario.goal_radius)


def cut_off(scenario: Scenario, obstacles: Sequence[Obstacle]) -> str | None:
    """What ``obstacles`` cut off from the goal, or None: a part of the spawn box or a
    dog's start that no body can walk from to the goal region (a body needs the larger
    of the two radii of clearance)."""
    if not obstacles:
        return None
    from shapely.geometry import Point as ShapelyPoint
    from shapely.geometry import box

    model, size = scenario.model, scenario.paddock_size
    clear = max(model.sheep_radius, model.dog_radius)
    parts = _free_parts(scenario, obstacles, clear, inset=clear)
    goal = _goal_disc(scenario)
    reaches_goal = [part.intersects(goal) for part in parts]
    (x0, y0), (x1, y1) = scenario.spawn
    spawn = box(x0, y0, x1, y1) if x1 > x0 and y1 > y0 else ShapelyPoint(x0, y0).buffer(0.5)
    for part, ok in zip(parts, reaches_goal, strict=True):
        if not ok and part.intersection(spawn).area > 1e-6:
            return "part of the flock's spawn box"
    for j, start in enumerate(scenario.dog_start):
        here = ShapelyPoint(np.clip(start, clear, size - clear)).buffer(clear)
        if not any(
            ok and part.intersects(here) for part, ok in zip(parts, reaches_goal, strict=True)
        ):
            return f"dog {j}'s start"
    return None


def too_narrow(scenario: Scenario, obstacles: Sequence[Obstacle]) -> bool:
    """True when the route's clearance (``route_clearance_factor`` * f_N from every
    obstacle; the paddock walls not inflated, as in :mod:`shepherd2d.route`) leaves the
    larger part of the spawn box no way to the goal: the flock would not fit through."""
    if not obstacles or not scenario.model.route:
        return False
    from shapely.geometry import box

    clear = scenario.model.route_clearance_factor * scenario.f_n
    (x0, y0), (x1, y1) = scenario.spawn
    if clear <= 0 or not (x1 > x0 and y1 > y0):
        return False
    spawn = box(x0, y0, x1, y1)
    parts = [
        p
        for p in _free_parts(scenario, obstacles, clear, inset=0.0)
        if p.intersection(spawn).area > 0
    ]
    if not parts:
        return False  # the spawn box lies wholly in the inflated zone: sheep walk out of it
    main = max(parts, key=lambda p: p.intersection(spawn).area)
    return not main.intersects(_goal_disc(scenario))


def _culprit(
    scenario: Scenario, initial: list[Obstacle], blocks: Callable[[list[Obstacle]], bool]
) -> str:
    """``obstacles[i]`` of the first initial obstacle whose removal lifts ``blocks``, or
    ``obstacles`` when no single one does."""
    for i, o in enumerate(scenario.obstacles):
        if any(o is q for q in initial) and not blocks([q for q in initial if q is not o]):
            return f"obstacles[{i}]"
    return "obstacles"


def check_fields(scenario: Scenario, *, source: str) -> None:
    """:class:`ScenarioError` for the first field of the wrong kind or outside the table's
    range: the cheap part of :func:`validate` (microseconds), which a world also runs on a
    :class:`Scenario` built directly, that no reader or ``replace`` has judged."""
    for attr in KIND_OF_ATTR:  # a scenario built in Python has not met a reader yet
        read_field(attr, getattr(scenario, attr), source=source)
    for spec in SCENARIO_FIELDS:  # the table's ranges, before anything is built on them
        problem = range_problem(spec, getattr(scenario, spec.attr))
        if problem is not None:
            raise ScenarioError(source, spec.path, problem)


def validate(scenario: Scenario, *, source: str) -> None:
    """Raise :class:`ScenarioError` for the first impossible or inconsistent field."""

    def fail(name: str, message: str) -> None:
        raise ScenarioError(source, name, message)

    check_fields(scenario, source=source)
    size = scenario.paddock_size
    if len(scenario.dog_start) != scenario.n_dogs:
        fail("dogs.start", f"gives {len(scenario.dog_start)} positions for {scenario.n_dogs} dogs")
    if scenario.goal_radius > size:
        fail(
            "goal.radius",
            f"must be at most the paddock side L = {size:g} m, got {scenario.goal_radius:g}",
        )

    def inside(p: Point) -> bool:
        return 0.0 <= p[0] <= size and 0.0 <= p[1] <= size

    if not inside(scenario.goal):
        fail("goal.position", f"{list(scenario.goal)} lies outside the paddock [0, {size}]^2")
    lo, hi = np.asarray(scenario.spawn[0]), np.asarray(scenario.spawn[1])
    if np.any(hi < lo):
        fail("flock.spawn", "max corner is below the min corner")
    if not (inside(scenario.spawn[0]) and inside(scenario.spawn[1])):
        fail("flock.spawn", f"box lies outside the paddock [0, {size}]^2")
    for j, start in enumerate(scenario.dog_start):
        if not inside(start):
            fail(f"dogs.start[{j}]", f"{list(start)} lies outside the paddock [0, {size}]^2")
    if len(scenario.obstacles) > MAX_OBSTACLES:
        fail(
            "obstacles", f"{len(scenario.obstacles)} obstacles, the most allowed is {MAX_OBSTACLES}"
        )
    for i, obstacle in enumerate(scenario.obstacles):
        check_obstacle(obstacle, scenario, source=source, where=f"obstacles[{i}]")
    # Free room: the flock needs about N discs of diameter r_a, in the spawn box and the goal.
    need = scenario.n_sheep * math.pi * (scenario.model.r_a / 2.0) ** 2
    fraction, area = _free_fraction(scenario, lo, hi)
    if fraction * max(area, 0.0) < need and not (area == 0.0 and fraction > 0):
        fail(
            "flock.spawn",
            f"leaves {fraction * area:.1f} m^2 free of obstacles, the flock "
            f"needs about {need:.1f} m^2",
        )
    initial = [o for o in scenario.obstacles if o.appear_at == 0]
    what = cut_off(scenario, initial)
    if what is not None:
        fail(
            _culprit(scenario, initial, lambda obs: cut_off(scenario, obs) is not None),
            f"cuts {what} off from the goal: no way through for a body",
        )
    if too_narrow(scenario, initial):
        width = 2 * scenario.model.route_clearance_factor * scenario.f_n
        fail(
            _culprit(scenario, initial, lambda obs: too_narrow(scenario, obs)),
            f"leaves the flock no way to the goal at least {width:.1f} m wide "
            "(2 route_clearance_factor f_N; [model] route = false allows it)",
        )
    free, need = goal_room(scenario, scenario.obstacles)  # dropped obstacles too: all at once
    if free < need:
        fail(
            "goal.radius",
            f"the goal region has {free:.1f} m^2 free inside the "
            f"paddock, the flock needs about {need:.1f} m^2",
        )
