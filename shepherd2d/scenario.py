"""Scenarios: presets and TOML files that start from a preset and override it.

A scenario fixes everything about an episode except its seed: paddock, goal,
flock, dogs, noise levels, step budget, model parameters and obstacles.
Validation errors are :class:`ScenarioError` with the file and the field named.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .obstacles import (
    MIN_OBSTACLE_SIZE,
    CircleObstacle,
    Obstacle,
    PolygonObstacle,
    thinner_than,
)
from .params import MODEL_FIELDS, ModelParams

Point = tuple[float, float]


class ScenarioError(ValueError):
    """A scenario is malformed or impossible; ``str()`` is one line naming file and field."""

    def __init__(self, source: str, fieldname: str, message: str) -> None:
        self.source, self.field, self.message = source, fieldname, message
        super().__init__(f"{source}: {fieldname}: {message}")


@dataclass(frozen=True)
class Scenario:
    """Everything about an episode but its seed."""

    name: str = "debie2021"
    """Preset or file this scenario came from (for reports)."""
    paddock_size: float = 500.0
    """Side L of the square paddock [0, L]^2 (m)."""
    goal: Point = (0.0, 0.0)
    """Goal position (m)."""
    goal_radius: float = 30.0
    """Success when every sheep centre is within this distance of the goal (m)."""
    n_sheep: int = 20
    """Number of sheep N."""
    spawn: tuple[Point, Point] = ((125.0, 125.0), (375.0, 375.0))
    """Box (min corner, max corner) in which sheep start uniformly."""
    n_dogs: int = 1
    """Number of dogs M."""
    dog_start: tuple[Point, ...] = ((0.0, 0.0),)
    """Start position of each dog (clamped inside the walls by the dog radius)."""
    actuation_noise: float = 0.0
    """Actuation noise level Act in [0, 1] (Eqs. 15-16)."""
    perception_noise: float = 0.0
    """Perception noise level in [0, 1]: sd = level * perception_scale * f_N on perceived sheep."""
    max_steps: int = 2000
    """Step budget; the episode is truncated after this many steps."""
    model: ModelParams = field(default_factory=ModelParams)
    """Sheep and dog rules (Table I and the decisions of docs/MODEL.md)."""
    obstacles: tuple[Obstacle, ...] = ()
    """Static obstacles; an obstacle with appear_at > 0 drops in at that step."""

    @property
    def f_n(self) -> float:
        return self.model.f_n(self.n_sheep)

    @property
    def diagonal(self) -> float:
        return math.sqrt(2.0) * self.paddock_size

    def replace(self, **changes: Any) -> Scenario:
        """A copy with fields changed, validated like a file."""
        if "n_sheep" in changes and "max_steps" not in changes and self.name == "strombom2014":
            changes["max_steps"] = strombom_budget(int(changes["n_sheep"]))
        out = dataclasses.replace(self, **changes)
        validate(out, source="<arguments>")
        return out

    def with_paddock(self, size: float) -> Scenario:
        """The same layout in a paddock of side ``size``: goal, spawn box and dog starts
        scale with it, as both presets define them relative to L; obstacles stay put."""
        if not (isinstance(size, (int, float)) and math.isfinite(size) and size > 0):
            raise ScenarioError("<arguments>", "paddock.size", f"must be positive, got {size}")
        k = size / self.paddock_size

        def scaled(p: Point) -> Point:
            return (p[0] * k, p[1] * k)

        return self.replace(
            paddock_size=float(size),
            goal=scaled(self.goal),
            spawn=(scaled(self.spawn[0]), scaled(self.spawn[1])),
            dog_start=tuple(scaled(p) for p in self.dog_start),
        )

    def for_flock(self, n_sheep: int) -> Scenario:
        """The same scenario sized for a flock of ``n_sheep`` (the benchmark's large flocks):
        beyond ``FLOCK_DENSITY_N`` sheep the paddock grows as sqrt(N / FLOCK_DENSITY_N), so
        the flock is as dense as that many in this paddock (goal, spawn and dog starts
        scale with it), and the goal radius is at least 1.5 r_a sqrt(N), half as wide
        again as the quarter disc in the corner the flock needs (N pi (r_a / 2)^2)."""
        if isinstance(n_sheep, bool) or not isinstance(n_sheep, int) or n_sheep < 1:
            return self.replace(n_sheep=n_sheep)  # refused there, naming the field
        sized = self
        if n_sheep > FLOCK_DENSITY_N:
            sized = self.with_paddock(
                round(self.paddock_size * math.sqrt(n_sheep / FLOCK_DENSITY_N), 1)
            )
        radius = max(sized.goal_radius, round(1.5 * self.model.r_a * math.sqrt(n_sheep), 1))
        return sized.replace(n_sheep=n_sheep, goal_radius=radius)

    def with_dogs(self, n_dogs: int) -> Scenario:
        """The same scenario with ``n_dogs`` dogs side by side, 4 m apart, from its first
        dog's start (:func:`default_dog_starts`)."""
        if isinstance(n_dogs, bool) or not isinstance(n_dogs, int) or n_dogs < 1:
            return self.replace(n_dogs=n_dogs)  # refused there, naming the field
        return self.replace(n_dogs=n_dogs, dog_start=default_dog_starts(n_dogs, self.dog_start[0]))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (used in reports and policy metadata)."""
        return {
            "name": self.name,
            "paddock_size": self.paddock_size,
            "goal": list(self.goal),
            "goal_radius": self.goal_radius,
            "n_sheep": self.n_sheep,
            "spawn": [list(p) for p in self.spawn],
            "n_dogs": self.n_dogs,
            "dog_start": [list(p) for p in self.dog_start],
            "actuation_noise": self.actuation_noise,
            "perception_noise": self.perception_noise,
            "max_steps": self.max_steps,
            "model": dataclasses.asdict(self.model),
            "obstacles": [_obstacle_dict(o) for o in self.obstacles],
        }


def _obstacle_dict(obstacle: Obstacle) -> dict[str, Any]:
    if isinstance(obstacle, CircleObstacle):
        return {
            "kind": "circle",
            "center": list(obstacle.center),
            "radius": obstacle.radius,
            "appear_at": obstacle.appear_at,
        }
    return {
        "kind": "polygon",
        "points": [list(p) for p in obstacle.points],
        "appear_at": obstacle.appear_at,
    }


FLOCK_DENSITY_N = 500
"""Flock size a scenario's own paddock holds in :meth:`Scenario.for_flock`."""


def strombom_budget(n_sheep: int) -> int:
    """Step budget 630 + 20 N used by the UNSW group for the classic arena."""
    return 630 + 20 * n_sheep


def debie2021() -> Scenario:
    """The paper's setup: L = 500, N = 20, goal at the lower-left corner, 2000 steps."""
    return Scenario()


def strombom2014() -> Scenario:
    """The classic arena: L = 150, sheep in [2L/3, L]^2, goal radius 15, 630 + 20 N steps."""
    return Scenario(
        name="strombom2014",
        paddock_size=150.0,
        goal=(0.0, 0.0),
        goal_radius=15.0,
        n_sheep=20,
        spawn=((100.0, 100.0), (150.0, 150.0)),
        dog_start=((5.0, 5.0),),
        max_steps=strombom_budget(20),
    )


PRESETS = {"debie2021": debie2021, "strombom2014": strombom2014}


def example_names() -> list[str]:
    """Scenario files shipped in the package (usable by name)."""
    folder = resources.files("shepherd2d") / "scenarios"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A preset name, a shipped example name, or a path to a TOML file."""
    text_name = str(name_or_path)
    if text_name in PRESETS:
        return PRESETS[text_name]()
    path = Path(text_name)
    if not path.suffix and text_name in example_names():
        resource = resources.files("shepherd2d") / "scenarios" / f"{text_name}.toml"
        return parse_scenario(resource.read_text(), source=text_name)
    if not path.exists():
        known = ", ".join([*PRESETS, *example_names()])
        raise ScenarioError(
            text_name, "scenario", f"no such preset or file (presets and examples: {known})"
        )
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(text_name, "scenario", f"cannot read file: {exc}") from None
    return parse_scenario(text, source=text_name)


@dataclass(frozen=True)
class ScenarioField:
    """One field of a scenario file: where it sits in the TOML, which :class:`Scenario`
    attribute it sets, how its value is read, and the command-line flag (if any) that
    overrides it.  ``SCENARIO_FIELDS`` is the one table the file parser, the
    validation messages and the command lines are built from."""

    path: str
    """``table.key`` in a scenario file, and the field name in error messages."""
    attr: str
    """Attribute of :class:`Scenario`."""
    kind: str
    """How the value is read: number, integer, point, points or box."""
    help: str
    """What it means (shown by ``--help`` where it has a flag)."""
    flag: str | None = None
    """Command-line option that overrides it."""
    metavar: str | None = None


SCENARIO_FIELDS: tuple[ScenarioField, ...] = (
    ScenarioField(
        "paddock.size",
        "paddock_size",
        "number",
        "side L of the square paddock (m); the goal, spawn box and dog starts scale with it",
        "--paddock",
        "L",
    ),
    ScenarioField("goal.position", "goal", "point", "goal position [x, y] (m)"),
    ScenarioField("goal.radius", "goal_radius", "number", "goal radius (m)", "--goal-radius", "R"),
    ScenarioField("flock.count", "n_sheep", "integer", "number of sheep N", "--sheep"),
    ScenarioField("flock.spawn", "spawn", "box", "spawn box [[xmin, ymin], [xmax, ymax]]"),
    ScenarioField(
        "dogs.count",
        "n_dogs",
        "integer",
        "number of dogs M (without dogs.start: side by side, 4 m apart, from the first start)",
        "--dogs",
        "M",
    ),
    ScenarioField("dogs.start", "dog_start", "points", "start position of each dog"),
    ScenarioField(
        "noise.actuation",
        "actuation_noise",
        "number",
        "actuation noise level in [0, 1] (default: the scenario's)",
        "--noise",
    ),
    ScenarioField(
        "noise.perception",
        "perception_noise",
        "number",
        "perception noise level in [0, 1] (default: the scenario's)",
        "--perception-noise",
    ),
    ScenarioField("episode.max_steps", "max_steps", "integer", "step budget", "--max-steps"),
)
"""Every field of a scenario file besides ``preset``, ``[model]`` and ``[[obstacles]]``."""

MAX_STEPS = 10_000_000
"""Largest step budget accepted (about 3 hours of one 20-sheep episode here)."""

FIELD_BY_PATH = {f.path: f for f in SCENARIO_FIELDS}
FLAG_OF_FIELD = {f.path: f.flag for f in SCENARIO_FIELDS if f.flag is not None}
"""Scenario field -> the command-line flag that sets it (for error messages)."""

_SCHEMA: dict[str, set[str]] = {}
for _field in SCENARIO_FIELDS:
    _table, _key = _field.path.split(".")
    _SCHEMA.setdefault(_table, set()).add(_key)
_OBSTACLE_KEYS = {"kind", "center", "radius", "points", "appear_at"}


def _number(source: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(source, name, f"expected a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise ScenarioError(source, name, "must be finite")
    return float(value)


def _integer(source: str, name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(source, name, f"expected an integer, got {type(value).__name__}")
    return int(value)


def _point(source: str, name: str, value: Any) -> Point:
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(source, name, "expected a point [x, y]")
    return (_number(source, f"{name}[0]", value[0]), _number(source, f"{name}[1]", value[1]))


def _points(source: str, name: str, value: Any) -> tuple[Point, ...]:
    if not isinstance(value, list):
        raise ScenarioError(source, name, "expected a list of points [[x, y], ...]")
    return tuple(_point(source, f"{name}[{i}]", v) for i, v in enumerate(value))


def _read_value(source: str, spec: ScenarioField, value: Any) -> Any:
    if spec.kind == "number":
        return _number(source, spec.path, value)
    if spec.kind == "integer":
        return _integer(source, spec.path, value)
    if spec.kind == "point":
        return _point(source, spec.path, value)
    points = _points(source, spec.path, value)
    if spec.kind == "box":
        if len(points) != 2:
            raise ScenarioError(source, spec.path, "expected [[xmin, ymin], [xmax, ymax]]")
        return (points[0], points[1])
    return points


def parse_scenario(text: str, *, source: str) -> Scenario:
    """Parse TOML text into a validated scenario."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "toml", f"not valid TOML: {exc}") from None
    preset = data.pop("preset", "debie2021")
    if preset not in PRESETS:
        raise ScenarioError(
            source, "preset", f"unknown preset {preset!r} (known: {', '.join(PRESETS)})"
        )
    base = PRESETS[preset]()
    changes: dict[str, Any] = {"name": Path(source).stem or source}
    obstacles_raw = data.pop("obstacles", [])
    model_raw = data.pop("model", {})
    for key, table in data.items():
        if key not in _SCHEMA:
            raise ScenarioError(source, key, "unknown key")
        if not isinstance(table, dict):
            raise ScenarioError(source, key, "expected a table")
        for sub in table:
            if sub not in _SCHEMA[key]:
                raise ScenarioError(source, f"{key}.{sub}", "unknown key")
    for spec in SCENARIO_FIELDS:
        table, key = spec.path.split(".")
        if key in data.get(table, {}):
            changes[spec.attr] = _read_value(source, spec, data[table][key])
    if "n_sheep" in changes and preset == "strombom2014" and "max_steps" not in changes:
        changes["max_steps"] = strombom_budget(changes["n_sheep"])
    if "n_dogs" in changes and "dog_start" not in changes:
        changes["dog_start"] = default_dog_starts(changes["n_dogs"], base.dog_start[0])
    if not isinstance(model_raw, dict):
        raise ScenarioError(source, "model", "expected a table")
    model_changes: dict[str, Any] = {}
    for key, value in model_raw.items():
        if key not in MODEL_FIELDS:
            raise ScenarioError(source, f"model.{key}", "unknown model parameter")
        default = getattr(base.model, key)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ScenarioError(source, f"model.{key}", "expected true or false")
        elif isinstance(default, int):
            value = _integer(source, f"model.{key}", value)
        elif isinstance(default, float):
            value = _number(source, f"model.{key}", value)
        elif not isinstance(value, str):
            raise ScenarioError(source, f"model.{key}", "expected a string")
        model_changes[key] = value
    try:
        changes["model"] = dataclasses.replace(base.model, **model_changes)
    except ValueError as exc:
        name, _, message = str(exc).partition(": ")
        raise ScenarioError(source, f"model.{name}", message) from None
    if not isinstance(obstacles_raw, list):
        raise ScenarioError(source, "obstacles", "expected an array of tables [[obstacles]]")
    changes["obstacles"] = tuple(
        _parse_obstacle(source, i, raw) for i, raw in enumerate(obstacles_raw)
    )
    scenario = dataclasses.replace(base, **changes)
    validate(scenario, source=source)
    return scenario


def _parse_obstacle(source: str, index: int, raw: Any) -> Obstacle:
    where = f"obstacles[{index}]"
    if not isinstance(raw, dict):
        raise ScenarioError(source, where, "expected a table")
    for key in raw:
        if key not in _OBSTACLE_KEYS:
            raise ScenarioError(source, f"{where}.{key}", "unknown key")
    appear_at = _integer(source, f"{where}.appear_at", raw.get("appear_at", 0))
    kind = raw.get("kind")
    if kind == "circle":
        for key in ("points",):
            if key in raw:
                raise ScenarioError(source, f"{where}.{key}", "not used by a circle")
        if "center" not in raw or "radius" not in raw:
            raise ScenarioError(source, where, "a circle needs center and radius")
        return CircleObstacle(
            center=_point(source, f"{where}.center", raw["center"]),
            radius=_number(source, f"{where}.radius", raw["radius"]),
            appear_at=appear_at,
        )
    if kind == "polygon":
        for key in ("center", "radius"):
            if key in raw:
                raise ScenarioError(source, f"{where}.{key}", "not used by a polygon")
        if "points" not in raw:
            raise ScenarioError(source, where, "a polygon needs points")
        pts = _points(source, f"{where}.points", raw["points"])
        try:
            return PolygonObstacle(points=pts, appear_at=appear_at)
        except ValueError as exc:
            raise ScenarioError(
                source, f"{where}.points", str(exc).removeprefix("points: ")
            ) from None
    raise ScenarioError(source, f"{where}.kind", f"expected 'circle' or 'polygon', got {kind!r}")


def default_dog_starts(count: int, first: Point) -> tuple[Point, ...]:
    """Dogs side by side along the bottom wall, 4 m apart, starting at ``first``."""
    return tuple((first[0] + 4.0 * j, first[1]) for j in range(count))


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
    if isinstance(obstacle, CircleObstacle):
        if 2.0 * obstacle.radius < MIN_OBSTACLE_SIZE:
            fail(
                f"{where}.radius",
                f"must be at least {MIN_OBSTACLE_SIZE / 2} m, got {obstacle.radius}",
            )
    elif thinner_than(obstacle.points, MIN_OBSTACLE_SIZE):
        fail(f"{where}.points", f"polygon is thinner than {MIN_OBSTACLE_SIZE} m somewhere")
    x0, y0, x1, y1 = obstacle.bounds()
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


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def _type_problem(kind: str, value: Any) -> str | None:
    """Why ``value`` is not of the field's kind, or None."""
    if kind == "integer":
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            return f"expected a whole number, got {value!r}"
        return None
    if kind == "number":
        if not _is_number(value) or not math.isfinite(value):
            return f"expected a finite number, got {value!r}"
        return None

    def is_point(p: Any) -> bool:
        return (
            isinstance(p, tuple | list)
            and len(p) == 2
            and all(_is_number(c) and math.isfinite(c) for c in p)
        )

    if kind == "point":
        return None if is_point(value) else f"expected a point (x, y), got {value!r}"
    if not isinstance(value, tuple | list) or not all(is_point(p) for p in value):
        return f"expected a sequence of points (x, y), got {value!r}"
    if kind == "box" and len(value) != 2:
        return "expected two corners (min, max)"
    return None


def validate(scenario: Scenario, *, source: str) -> None:
    """Raise :class:`ScenarioError` for the first impossible or inconsistent field."""

    def fail(name: str, message: str) -> None:
        raise ScenarioError(source, name, message)

    for spec in SCENARIO_FIELDS:  # the Python API builds scenarios without a file's reader
        problem = _type_problem(spec.kind, getattr(scenario, spec.attr))
        if problem is not None:
            fail(spec.path, problem)
    if not isinstance(scenario.model, ModelParams):
        fail("model", f"expected ModelParams, got {type(scenario.model).__name__}")
    if not all(isinstance(o, CircleObstacle | PolygonObstacle) for o in scenario.obstacles):
        fail("obstacles", "expected CircleObstacle or PolygonObstacle objects")
    size = scenario.paddock_size
    if not (math.isfinite(size) and size > 0):
        fail("paddock.size", f"must be positive, got {size}")
    if scenario.n_sheep < 1:
        fail("flock.count", f"must be at least 1, got {scenario.n_sheep}")
    if scenario.n_dogs < 1:
        fail("dogs.count", f"must be at least 1, got {scenario.n_dogs}")
    if len(scenario.dog_start) != scenario.n_dogs:
        fail("dogs.start", f"gives {len(scenario.dog_start)} positions for {scenario.n_dogs} dogs")
    if not 1 <= scenario.max_steps <= MAX_STEPS:
        fail("episode.max_steps", f"must lie in [1, {MAX_STEPS}], got {scenario.max_steps}")
    for name, level in (
        ("noise.actuation", scenario.actuation_noise),
        ("noise.perception", scenario.perception_noise),
    ):
        if not (0.0 <= level <= 1.0):
            fail(name, f"must lie in [0, 1], got {level}")
    if not (scenario.goal_radius > 0):
        fail("goal.radius", f"must be positive, got {scenario.goal_radius}")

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
