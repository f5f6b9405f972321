"""The one table of scenario fields and the one set of value readers.

Every value that becomes part of a :class:`~shepherd2d.scenario.Scenario` is read here,
wherever it comes from: a scenario file (:func:`~shepherd2d.scenario.parse_scenario`),
``Scenario.replace``, or an environment's keyword arguments.  A reader converts the value
to the type a scenario holds (a float where a float is held, tuples of floats for points)
or raises a :class:`ScenarioError` naming the field; only the wording of the message
depends on where the value came from (:data:`FILE` or :data:`ARGUMENTS`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..obstacles import CircleObstacle, Obstacle, PolygonObstacle
from ..params import ModelParams, Range, shown

Point = tuple[float, float]

MIN_PADDOCK = 10.0
"""Smallest paddock side (m): room for a few bodies and the thinnest obstacle (4 m) between
the walls; below it no flock fits (the spawn-room check would refuse it anyway)."""
MAX_PADDOCK = 100_000.0
"""Largest paddock side (m), 200 times the paper's 500 m: a sheep walks 1 m a step, so
crossing it takes 10^5 of the 10^7 steps a budget may have, and ``for_flock`` reaches only
7.1 km at the largest flock.  Beyond it distances stop meaning anything physical (at 1e308
they overflow to infinity and every observation is 0)."""
MAX_SHEEP = 100_000
"""Most sheep in one episode: ten times the benchmark's largest flock (10,000); one
episode of 100,000 sheep takes ~0.4 GB and ~15 s to build."""
MAX_DOGS = 64
"""Most dogs in one episode (every dog perceives every sheep: memory and time grow as
dogs x sheep); a team of 64 side by side, 4 m apart, is 252 m wide."""
MAX_STEPS = 10_000_000
"""Largest step budget accepted (about 3 hours of one 20-sheep episode here)."""


class ScenarioError(ValueError):
    """A scenario is malformed or impossible; ``str()`` is one line naming file and field."""

    def __init__(self, source: str, fieldname: str, message: str) -> None:
        self.source, self.field, self.message = source, fieldname, message
        super().__init__(f"{source}: {fieldname}: {message}")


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
    range: Range | None = None
    """The valid values of a number or integer field (:func:`range_problem`); the field's
    other rules, relative to the rest of the scenario, are :func:`..validation.validate`'s."""


SCENARIO_FIELDS: tuple[ScenarioField, ...] = (
    ScenarioField(
        "paddock.size",
        "paddock_size",
        "number",
        "side L of the square paddock (m); the goal, spawn box and dog starts scale with it",
        "--paddock",
        "L",
        Range(MIN_PADDOCK, MAX_PADDOCK),
    ),
    ScenarioField("goal.position", "goal", "point", "goal position [x, y] (m)"),
    ScenarioField(
        "goal.radius",
        "goal_radius",
        "number",
        "goal radius (m), at most the paddock side L",
        "--goal-radius",
        "R",
        Range(0.0, MAX_PADDOCK, low_open=True),
    ),
    ScenarioField(
        "flock.count",
        "n_sheep",
        "integer",
        "number of sheep N",
        "--sheep",
        None,
        Range(1, MAX_SHEEP),
    ),
    ScenarioField("flock.spawn", "spawn", "box", "spawn box [[xmin, ymin], [xmax, ymax]]"),
    ScenarioField(
        "dogs.count",
        "n_dogs",
        "integer",
        "number of dogs M (without dogs.start: side by side, 4 m apart, from the first start)",
        "--dogs",
        "M",
        Range(1, MAX_DOGS),
    ),
    ScenarioField("dogs.start", "dog_start", "points", "start position of each dog"),
    ScenarioField(
        "noise.actuation",
        "actuation_noise",
        "number",
        "actuation noise level in [0, 1] (default: the scenario's)",
        "--noise",
        None,
        Range(0.0, 1.0),
    ),
    ScenarioField(
        "noise.perception",
        "perception_noise",
        "number",
        "perception noise level in [0, 1] (default: the scenario's)",
        "--perception-noise",
        None,
        Range(0.0, 1.0),
    ),
    ScenarioField(
        "episode.max_steps",
        "max_steps",
        "integer",
        "step budget",
        "--max-steps",
        None,
        Range(1, MAX_STEPS),
    ),
)
"""Every field of a scenario file besides ``preset``, ``[model]`` and ``[[obstacles]]``."""

FIELD_BY_PATH = {f.path: f for f in SCENARIO_FIELDS}
RANGE_OF_ATTR: dict[str, Range] = {f.attr: f.range for f in SCENARIO_FIELDS if f.range is not None}
"""Scenario attribute -> its valid values (the table's ranges)."""
FLAG_OF_FIELD = {f.path: f.flag for f in SCENARIO_FIELDS if f.flag is not None}
"""Scenario field -> the command-line flag that sets it (for error messages)."""

KIND_OF_ATTR: dict[str, str] = {f.attr: f.kind for f in SCENARIO_FIELDS} | {
    "model": "model",
    "obstacles": "obstacles",
}
"""How every :class:`Scenario` attribute but ``name`` is read: the table's kinds, plus the
two a file writes as tables of their own (``[model]``, ``[[obstacles]]``)."""
SCENARIO_KEYWORDS: tuple[str, ...] = tuple(KIND_OF_ATTR)
"""The scenario attributes an environment takes as keyword arguments (every field of
:class:`Scenario` in declaration order, but ``name``, which says where one came from)."""
_PATH_OF_ATTR = {f.attr: f.path for f in SCENARIO_FIELDS}
_ATTR_OF_PATH = {f.path: f.attr for f in SCENARIO_FIELDS}

KIND_TEXT = {
    "number": "a finite number",
    "integer": "an integer",
    "point": "a point (x, y) of finite numbers",
    "points": "a sequence of points ((x, y), ...)",
    "box": "two corners ((xmin, ymin), (xmax, ymax))",
    "model": "a ModelParams",
    "obstacles": "a sequence of CircleObstacle / PolygonObstacle",
}
"""What a value of each kind is, for a refusal that names a whole field."""


@dataclass(frozen=True)
class Notation:
    """How a reader's messages write what it expected and what it was given."""

    point: str
    points: str
    box: str
    shows_value: bool
    """Show the refused value (``got 'big' (str)``), or for a file only the TOML type of a
    refused scalar (``got str``), a file's line and column being easy to find."""

    def got(self, value: Any, *, scalar: bool = True) -> str:
        if self.shows_value:
            return f", got {shown(value)} ({type(value).__name__})"
        return f", got {type(value).__name__}" if scalar else ""


FILE = Notation(
    point="a point [x, y]",
    points="a list of points [[x, y], ...]",
    box="[[xmin, ymin], [xmax, ymax]]",
    shows_value=False,
)
"""Values read from a scenario file (TOML arrays and types)."""
ARGUMENTS = Notation(
    point="a point (x, y)",
    points="a sequence of points ((x, y), ...)",
    box="two corners ((xmin, ymin), (xmax, ymax))",
    shows_value=True,
)
"""Values given in Python: ``Scenario.replace`` and the environments' keywords."""


def read_number(value: Any, *, source: str, name: str, notation: Notation) -> float:
    """A finite real number as a float (bools, strings and complex numbers refused)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ScenarioError(source, name, f"expected a number{notation.got(value)}")
    try:
        number = float(value)
    except OverflowError:  # an int beyond the floats
        number = math.inf
    if not math.isfinite(number):
        got = f", got {shown(value)}" if notation.shows_value else ""
        raise ScenarioError(source, name, f"must be finite{got}")
    return number


def range_problem(spec: ScenarioField, value: Any) -> str | None:
    """Why ``value`` lies outside the field's range (``must lie in [1, 100000], got 0``),
    or None (also for a field without one)."""
    return None if spec.range is None else spec.range.refusal(value)


def read_integer(value: Any, *, source: str, name: str, notation: Notation) -> int:
    """A whole number as an int (bools and whole floats such as ``30.0`` refused)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ScenarioError(source, name, f"expected an integer{notation.got(value)}")
    return int(value)


def _items(value: Any) -> list[Any] | None:
    """The items of a list, tuple or (at least 1-d) array, or None for anything else."""
    if isinstance(value, list | tuple) or (isinstance(value, np.ndarray) and value.ndim >= 1):
        return list(value)
    return None


def read_point(value: Any, *, source: str, name: str, notation: Notation) -> Point:
    """Two finite numbers ``(x, y)``."""
    items = _items(value)
    if items is None or len(items) != 2:
        raise ScenarioError(
            source, name, f"expected {notation.point}{notation.got(value, scalar=False)}"
        )
    x = read_number(items[0], source=source, name=f"{name}[0]", notation=notation)
    y = read_number(items[1], source=source, name=f"{name}[1]", notation=notation)
    return (x, y)


def read_points(value: Any, *, source: str, name: str, notation: Notation) -> tuple[Point, ...]:
    """Any number of points."""
    items = _items(value)
    if items is None:
        raise ScenarioError(
            source, name, f"expected {notation.points}{notation.got(value, scalar=False)}"
        )
    return tuple(
        read_point(p, source=source, name=f"{name}[{i}]", notation=notation)
        for i, p in enumerate(items)
    )


def read_box(value: Any, *, source: str, name: str, notation: Notation) -> tuple[Point, Point]:
    """Two corners (min, max); every point is read before the count is judged."""
    points = read_points(value, source=source, name=name, notation=notation)
    if len(points) != 2:
        raise ScenarioError(
            source, name, f"expected {notation.box}{notation.got(value, scalar=False)}"
        )
    return (points[0], points[1])


def read_model(value: Any, *, source: str, name: str, notation: Notation) -> ModelParams:
    """A :class:`ModelParams` (it checks its own fields)."""
    if not isinstance(value, ModelParams):
        raise ScenarioError(source, name, f"expected a ModelParams{notation.got(value)}")
    return value


def read_obstacles(
    value: Any, *, source: str, name: str, notation: Notation
) -> tuple[Obstacle, ...]:
    """A sequence of obstacles (each checks its own geometry)."""
    items = _items(value)
    if items is None:
        expected = "a sequence of CircleObstacle / PolygonObstacle"
        raise ScenarioError(source, name, f"expected {expected}{notation.got(value)}")
    for i, obstacle in enumerate(items):
        if not isinstance(obstacle, CircleObstacle | PolygonObstacle):
            raise ScenarioError(
                source,
                f"{name}[{i}]",
                f"expected a CircleObstacle or PolygonObstacle{notation.got(obstacle)}",
            )
    return tuple(items)


_READERS = {
    "number": read_number,
    "integer": read_integer,
    "point": read_point,
    "points": read_points,
    "box": read_box,
    "model": read_model,
    "obstacles": read_obstacles,
}


def read_value(kind: str, value: Any, *, source: str, name: str, notation: Notation) -> Any:
    """``value`` read as a field of ``kind`` (a key of :data:`KIND_TEXT`)."""
    return _READERS[kind](value, source=source, name=name, notation=notation)


def read_parameter(default: Any, value: Any, *, source: str, name: str) -> Any:
    """A file's ``[model]`` value, read as the type of the parameter's default (true or
    false, an integer, a number or a string); :class:`ModelParams` judges its range."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ScenarioError(source, name, "expected true or false")
        return value
    if isinstance(default, int):
        return read_integer(value, source=source, name=name, notation=FILE)
    if isinstance(default, float):
        return read_number(value, source=source, name=name, notation=FILE)
    if not isinstance(value, str):
        raise ScenarioError(source, name, "expected a string")
    return value


def read_field(attr: str, value: Any, *, source: str) -> Any:
    """A :class:`Scenario` attribute's value given in Python, read as :data:`ARGUMENTS`;
    a refusal names the whole file field (``goal.position``, ``obstacles``), as the
    validation of a scenario does."""
    kind = KIND_OF_ATTR[attr]
    path = _PATH_OF_ATTR.get(attr, attr)
    try:
        return read_value(kind, value, source=source, name=path, notation=ARGUMENTS)
    except ScenarioError:
        raise ScenarioError(
            source, path, f"expected {KIND_TEXT[kind]}{ARGUMENTS.got(value)}"
        ) from None


def read_keywords(keywords: Mapping[str, Any], *, source: str) -> dict[str, Any]:
    """Scenario keyword arguments (attribute names, :data:`SCENARIO_KEYWORDS`) read as
    :data:`ARGUMENTS`, in the table's order; a refusal names the keyword and the part of
    it refused (``goal[1]``, ``obstacles[0]``)."""
    return {
        attr: read_value(kind, keywords[attr], source=source, name=attr, notation=ARGUMENTS)
        for attr, kind in KIND_OF_ATTR.items()
        if attr in keywords
    }


def keyword_of(path: str) -> str:
    """The keyword a file field's error is about: ``flock.count`` -> ``n_sheep``,
    ``dogs.start[0]`` -> ``dog_start[0]`` (names without a keyword stay as they are)."""
    root, bracket, rest = path.partition("[")
    return _ATTR_OF_PATH.get(root, root) + bracket + rest
