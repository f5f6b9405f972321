"""Obstacle geometry: circles and (possibly non-convex) polygons.

An obstacle is pure geometry; the world turns it into static pymunk shapes and
the dog's path planner into convex pieces and way-points.
"""

from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass, field

import numpy as np
import pymunk.autogeometry
import shapely
from shapely.geometry import Polygon

MIN_OBSTACLE_SIZE = 4.0
"""Smallest circle diameter / polygon thickness accepted (m); thinner
shapes could be crossed by a body within one physics sub-step."""
MAX_POLYGON_VERTICES = 256
"""Most vertices one polygon may have: the dog's planner places a way-point at every
convex corner and compares every pair of them when obstacles change."""
THICKNESS_SLACK = 0.01
"""Tolerance of the thickness test (m): a 4 m square passes, a 3.98 m one does not."""
MAX_COORDINATE = 1e6
"""Largest coordinate (absolute value) and radius of an obstacle (m): ten times the largest
paddock (100 km) with its margin, so the geometry library (GEOS) only ever sees numbers
whose areas and buffers stay finite; a scenario further bounds an obstacle to its own
paddock (``scenario.validation.OBSTACLE_MARGIN``)."""


def _beyond(value: float) -> bool:
    return abs(value) > MAX_COORDINATE


def check_appear_at(value: object) -> int:
    """The step an obstacle drops in at, as an int: a whole number >= 0, by the rule of the
    scenario readers' integers (an ``int`` or numpy integer; bools, strings and floats such
    as ``1.5`` or ``30.0`` refused), so the API accepts exactly what a scenario file does;
    the file reader calls this too.  ValueError ``appear_at: ...`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(
            f"appear_at: expected an integer, got {reprlib.repr(value)} ({type(value).__name__})"
        )
    step = int(value)
    if step < 0:
        raise ValueError(f"appear_at: must be >= 0, got {step}")
    return step


@dataclass(frozen=True)
class CircleObstacle:
    """A solid disc."""

    center: tuple[float, float]
    radius: float
    appear_at: int = 0
    """Step at which the obstacle drops into the paddock (0: present from the start)."""
    kind: str = field(default="circle", init=False)

    def __post_init__(self) -> None:
        try:
            x, y = (float(v) for v in self.center)
        except (TypeError, ValueError):
            raise ValueError(f"center: expected a point (x, y), got {self.center!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"center: must be finite, got {self.center!r}")
        if _beyond(x) or _beyond(y):
            raise ValueError(
                f"center: coordinates must lie in [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}] m, "
                f"got {self.center!r}"
            )
        radius = self.radius
        if isinstance(radius, bool) or not isinstance(radius, (int, float)):
            raise ValueError(f"radius: expected a number, got {radius!r}")
        if not (math.isfinite(radius) and 0 < radius <= MAX_COORDINATE):
            raise ValueError(f"radius: must lie in (0, {MAX_COORDINATE:g}] m, got {radius!r}")
        object.__setattr__(self, "center", (x, y))
        object.__setattr__(self, "radius", float(radius))
        object.__setattr__(self, "appear_at", check_appear_at(self.appear_at))

    def contains(self, point: np.ndarray, margin: float = 0.0) -> bool:
        return bool(math.dist(point, self.center) < self.radius + margin)

    def bounds(self) -> tuple[float, float, float, float]:
        x, y = self.center
        return (x - self.radius, y - self.radius, x + self.radius, y + self.radius)

    def nearest_exterior(self, point: np.ndarray, clearance: float) -> np.ndarray:
        """Nearest point at least ``clearance`` outside the disc."""
        c = np.asarray(self.center)
        d = point - c
        norm = float(np.linalg.norm(d))
        u = d / norm if norm > 0 else np.array([1.0, 0.0])
        return c + u * (self.radius + clearance)


@dataclass(frozen=True)
class PolygonObstacle:
    """A solid simple polygon given by its outline (either winding; made counter-clockwise)."""

    points: tuple[tuple[float, float], ...]
    appear_at: int = 0
    """Step at which the obstacle drops into the paddock (0: present from the start)."""
    kind: str = field(default="polygon", init=False)

    def __post_init__(self) -> None:
        try:
            pts = [tuple(map(float, p)) for p in self.points]
        except (TypeError, ValueError):
            raise ValueError("points: expected a list of points (x, y)") from None
        if any(len(p) != 2 or not all(map(math.isfinite, p)) for p in pts):
            raise ValueError("points: every point needs two finite coordinates")
        if any(_beyond(v) for p in pts for v in p):
            raise ValueError(
                f"points: coordinates must lie in [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}] m"
            )
        if len(pts) >= 2 and pts[0] == pts[-1]:
            pts = pts[:-1]
        if len(pts) < 3:
            raise ValueError("points: a polygon needs at least 3 distinct points")
        if len(pts) > MAX_POLYGON_VERTICES:
            raise ValueError(
                f"points: {len(pts)} vertices, more than the {MAX_POLYGON_VERTICES} allowed"
            )
        for i in range(len(pts)):
            if pts[i] == pts[i - 1]:
                raise ValueError(f"points: point {i % len(pts)} repeats the point before it")
        problem = outline_problem(pts)
        if problem is not None:
            raise ValueError(f"points: {problem}")
        if signed_area(pts) < 0:
            pts.reverse()
        object.__setattr__(self, "points", tuple(pts))
        object.__setattr__(self, "appear_at", check_appear_at(self.appear_at))

    def contains(self, point: np.ndarray, margin: float = 0.0) -> bool:
        inside = point_in_polygon(point, self.points)
        if inside or margin <= 0:
            return inside
        return distance_to_outline(point, self.points) < margin

    def bounds(self) -> tuple[float, float, float, float]:
        arr = np.asarray(self.points)
        return (*arr.min(axis=0), *arr.max(axis=0))

    def nearest_exterior(self, point: np.ndarray, clearance: float) -> np.ndarray:
        """Nearest point at least ``clearance`` outside the polygon (off its nearest edge)."""
        nearest, distance, edges = _nearest_on_edges(point, self.points)
        i = int(np.argmin(distance))
        edge = edges[i] / np.linalg.norm(edges[i])
        outward = np.array([edge[1], -edge[0]])  # counter-clockwise outline: right normal is out
        return nearest[i] + outward * clearance

    def convex_pieces(self) -> list[list[tuple[float, float]]]:
        """Counter-clockwise convex pieces whose union is the polygon."""
        if is_convex(self.points):
            return [list(self.points)]
        closed = [*self.points, self.points[0]]
        pieces = pymunk.autogeometry.convex_decomposition(closed, 0.0)
        out = []
        for piece in pieces:
            pts = [(float(v.x), float(v.y)) for v in piece]
            if pts[0] == pts[-1]:
                pts = pts[:-1]
            if signed_area(pts) < 0:
                pts.reverse()
            out.append(pts)
        return out


Obstacle = CircleObstacle | PolygonObstacle


def signed_area(pts: list[tuple[float, float]] | tuple[tuple[float, float], ...]) -> float:
    arr = np.asarray(pts, dtype=float)
    x, y = arr[:, 0], arr[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def is_convex(pts: tuple[tuple[float, float], ...] | list[tuple[float, float]]) -> bool:
    arr = np.asarray(pts, dtype=float)
    edges = np.roll(arr, -1, axis=0) - arr
    cross = edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)
    return bool(np.all(cross >= -1e-12) or np.all(cross <= 1e-12))


def outline_problem(pts: list[tuple[float, float]]) -> str | None:
    """Why the closed outline is no simple polygon (crossing or touching itself, a
    zero-width spike, no area), or None.  GEOS's validity test is O(n log n)."""
    polygon = Polygon(pts)
    if not polygon.is_valid:
        reason = shapely.is_valid_reason(polygon)
        where = reason[reason.find("[") :] if "[" in reason else ""
        xy = where.strip("[]").split()
        at = f" at ({float(xy[0]):g}, {float(xy[1]):g})" if len(xy) == 2 else ""
        return f"the outline crosses or touches itself{at}"
    if polygon.area < 1e-9:
        return "the polygon has zero area"
    return None


def thinner_than(pts: tuple[tuple[float, float], ...], size: float) -> bool:
    """True when some part of the polygon is thinner than ``size``: an opening (erode,
    then dilate, by ``size / 2`` with mitred corners) would remove area from it."""
    polygon = Polygon(pts)
    r = size / 2.0 - THICKNESS_SLACK
    eroded = polygon.buffer(-r, join_style="mitre", mitre_limit=10.0)
    opened = eroded.buffer(r, join_style="mitre", mitre_limit=10.0)
    return polygon.difference(opened).area > 1e-6 * max(polygon.area, 1.0)


def point_in_polygon(point: np.ndarray, pts: tuple[tuple[float, float], ...]) -> bool:
    x, y = float(point[0]), float(point[1])
    inside = False
    n = len(pts)
    for i in range(n):
        x1, y1 = pts[i]
        x2, y2 = pts[(i + 1) % n]
        if (y1 > y) != (y2 > y):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if xc > x:
                inside = not inside
    return inside


def _nearest_on_edges(
    point: np.ndarray, pts: tuple[tuple[float, float], ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per edge of the outline: the nearest point to ``point``, its distance, the edge."""
    arr = np.asarray(pts, dtype=float)
    a, b = arr, np.roll(arr, -1, axis=0)
    ab = b - a
    t = np.clip(
        np.einsum("ij,ij->i", np.asarray(point) - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0
    )
    nearest = a + t[:, None] * ab
    return nearest, np.linalg.norm(nearest - np.asarray(point), axis=1), ab


def distance_to_outline(point: np.ndarray, pts: tuple[tuple[float, float], ...]) -> float:
    return float(np.min(_nearest_on_edges(point, pts)[1]))
