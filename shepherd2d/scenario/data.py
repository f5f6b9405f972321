"""The scenario: everything about an episode but its seed, and the presets.

A scenario fixes paddock, goal, flock, dogs, noise levels, step budget, model parameters
and obstacles.  ``replace`` and the derived scenarios (``with_paddock``, ``for_flock``,
``with_dogs``) read their values with the readers of :mod:`.fields` and validate the
result (:mod:`.validation`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from ..obstacles import CircleObstacle, Obstacle
from ..params import ModelParams
from .fields import (
    FIELD_BY_PATH,
    KIND_OF_ATTR,
    SCENARIO_KEYWORDS,
    Point,
    ScenarioError,
    range_problem,
    read_field,
)
from .validation import validate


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

    @property
    def follows_strombom_budget(self) -> bool:
        """Whether the step budget is still the strombom2014 preset's rule 630 + 20 N, which
        a new flock size then re-derives; a budget set explicitly (``--max-steps``,
        ``replace(max_steps=...)``) is kept when the flock is resized."""
        return self.name == "strombom2014" and self.max_steps == strombom_budget(self.n_sheep)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with fields changed, validated like a file.  Each change is read as
        Python arguments are (:func:`.fields.read_field`: an int where a float is held
        becomes a float, points become tuples of floats); a value of the wrong type is a
        :class:`ScenarioError` naming the file field (``flock.count``)."""
        unknown = sorted(set(changes) - {"name", *SCENARIO_KEYWORDS})
        if unknown:
            raise TypeError(
                f"Scenario.replace: unexpected keyword argument(s) {', '.join(unknown)}; "
                f"accepted: {', '.join(['name', *SCENARIO_KEYWORDS])}"
            )
        read = {
            attr: read_field(attr, changes[attr], source="<arguments>")
            for attr in KIND_OF_ATTR
            if attr in changes
        }
        if "name" in changes:
            read["name"] = changes["name"]
        if "n_sheep" in read and "max_steps" not in read and self.follows_strombom_budget:
            read["max_steps"] = strombom_budget(read["n_sheep"])
        out = dataclasses.replace(self, **read)
        validate(out, source="<arguments>")
        return out

    def with_paddock(self, size: float) -> Scenario:
        """The same layout in a paddock of side ``size``: goal, spawn box and dog starts
        scale with it, as both presets define them relative to L; obstacles stay put."""
        size = read_field("paddock_size", size, source="<arguments>")
        problem = range_problem(FIELD_BY_PATH["paddock.size"], size)
        if problem is not None:  # before scaling: 1e308 / 500 * 375 would overflow
            raise ScenarioError("<arguments>", "paddock.size", problem)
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
        if not _valid_count("flock.count", n_sheep):  # before a paddock is sized for it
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
        if not _valid_count("dogs.count", n_dogs):  # before n_dogs starts are made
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


def _valid_count(path: str, value: Any) -> bool:
    """Whether ``value`` is an int (not a bool) in the range of the table's field ``path``."""
    return (
        isinstance(value, int)
        and not isinstance(value, bool)
        and range_problem(FIELD_BY_PATH[path], value) is None
    )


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


def default_dog_starts(count: int, first: Point) -> tuple[Point, ...]:
    """Dogs side by side along the bottom wall, 4 m apart, starting at ``first``."""
    return tuple((first[0] + 4.0 * j, first[1]) for j in range(count))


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
