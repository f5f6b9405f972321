"""Placing bodies clear of obstacles: where a drop (or a restart among dropped obstacles)
moves the bodies caught under one.

A body whose disc overlaps a new obstacle first tries the plain push-out beyond the
obstacle's nearest edge; any body left overlapping an obstacle or a wall goes to the
nearest free place (:class:`FreeRegion`: the paddock less every obstacle grown by the
body's radius, shapely), spread along the obstacle when a crowd lands in a pocket.  Nothing
here moves a body: the functions answer where each must go, and the world moves them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .geometry import ObstacleGeometry, admissible_points, intruding_bodies
from .obstacles import CircleObstacle, Obstacle
from .scenario import Scenario, ScenarioError

DROP_CLEARANCE = 0.05
"""Gap (m) beyond its radius that a body moved by a drop keeps from the obstacles: the
engine then finds no contact with them to resolve, so nothing is flung."""
OVERLAP_TOL = 1e-6
"""How far (m) a disc may reach into an obstacle and still count as outside it: the
rounding of the hard-wall projection (:func:`.geometry.keep_out`), which leaves a body
exactly its radius off a surface."""
FREE_QUAD_SEGS = 16
"""Segments per quarter circle of the free region's round edges."""
SPREAD_WINDOWS = (4.0, 16.0, 64.0, 1e9)
"""Half-widths, in body widths beyond the nearest free point, of the windows round a
moved body searched for a place off the other bodies (the last: the whole paddock)."""
SPREAD_QUAD_SEGS = 4
"""Segments per quarter circle of the discs the other bodies rule out."""


def near_any(
    obstacles: Sequence[Obstacle], bounds: np.ndarray, p: np.ndarray, margin: float
) -> bool:
    """``any(o.contains(p, margin) for o in obstacles)``, asked only of the obstacles whose
    bounding box (``bounds``, one row x0, y0, x1, y1 each) grown by ``margin`` holds ``p``:
    the same answer, without a Python call per obstacle of a crowded paddock."""
    x, y = float(p[0]), float(p[1])
    near = np.flatnonzero(
        (bounds[:, 0] - margin <= x)
        & (x <= bounds[:, 2] + margin)
        & (bounds[:, 1] - margin <= y)
        & (y <= bounds[:, 3] + margin)
    )
    return any(obstacles[i].contains(p, margin) for i in near)


def obstacle_bounds(obstacles: Sequence[Obstacle]) -> np.ndarray:
    """(P, 4) bounding boxes of ``obstacles``, for :func:`near_any`."""
    return np.asarray([o.bounds() for o in obstacles], dtype=float).reshape(-1, 4)


class FreeRegion:
    """Where a body of one radius may stand among a set of obstacles: the paddock shrunk
    by the radius, less every obstacle grown by the radius plus ``DROP_CLEARANCE``
    (shapely, built once per drop and radius), and the nearest such place to a body.

    The round edges are polygons of ``FREE_QUAD_SEGS`` segments a quarter circle whose
    chords lie outside the true grown outline (the buffer distance is divided by the
    cosine of half a segment's angle), so every point of the region keeps at least the
    radius plus ``DROP_CLEARANCE`` off every obstacle; each place handed out is checked
    again on the exact geometry of the kernels (:func:`.geometry.admissible_points`).
    """

    def __init__(self, obstacles: Sequence[Obstacle], radius: float, size: float) -> None:
        import shapely

        self.radius, self.size = radius, size
        widen = 1.0 / math.cos(math.pi / (4 * FREE_QUAD_SEGS))
        grow = radius + DROP_CLEARANCE
        shapes = [
            shapely.Point(o.center).buffer((o.radius + grow) * widen, quad_segs=FREE_QUAD_SEGS)
            if isinstance(o, CircleObstacle)
            else shapely.Polygon(o.points).buffer(grow * widen, quad_segs=FREE_QUAD_SEGS)
            for o in obstacles
        ]
        paddock = shapely.box(radius, radius, size - radius, size - radius)
        self.free = paddock.difference(shapely.union_all(shapes)) if shapes else paddock

    def place(
        self,
        p: np.ndarray,
        others: np.ndarray,
        radii: np.ndarray,
        body: int,
        geometry: ObstacleGeometry,
    ) -> np.ndarray | None:
        """The free place nearest to ``body`` (now at ``p``) where it lands on no other
        body (``others``: every body's position as placed so far, ``radii`` their radii);
        None when the region is empty.

        The nearest point of the region when nobody stands there; else the nearest point
        of the region near ``p`` less the discs the other bodies there rule out, in
        windows growing round ``p`` (a crowd moved into a pocket that holds only a few of
        them spreads along the obstacle instead of landing on one spot, where the
        engine would fling them apart).  Where the whole paddock is that crowded: the
        nearest free point regardless.  Each answer is checked on the kernels' exact
        geometry; when rounding at a sliver fails that check, rings of points round ``p``
        are searched outward (:meth:`_search`)."""
        import shapely
        from shapely.ops import nearest_points

        if self.free.is_empty:
            return None
        r, size = self.radius, self.size
        point = shapely.Point(float(p[0]), float(p[1]))
        q = self._point(nearest_points(self.free, point)[0])
        if self._fits(q, others, radii, body, geometry):
            return q
        widen = 1.0 / math.cos(math.pi / (4 * SPREAD_QUAD_SEGS))
        reach = r + float(radii.max())
        start = float(np.hypot(*(q - p)))
        for width in SPREAD_WINDOWS:
            w = start + width * reach
            x0, y0, x1, y1 = p[0] - w, p[1] - w, p[0] + w, p[1] + w
            near = np.flatnonzero(
                (others[:, 0] >= x0 - reach)
                & (others[:, 0] <= x1 + reach)
                & (others[:, 1] >= y0 - reach)
                & (others[:, 1] <= y1 + reach)
            )
            near = near[near != body]
            local = shapely.clip_by_rect(self.free, x0, y0, x1, y1)
            if len(near):
                taken = shapely.union_all(
                    [
                        shapely.Point(others[o]).buffer(
                            (r + radii[o]) * widen, quad_segs=SPREAD_QUAD_SEGS
                        )
                        for o in near
                    ]
                )
                local = local.difference(taken)
            if local.is_empty:
                continue
            spread = self._point(nearest_points(local, point)[0])
            if self._fits(spread, others, radii, body, geometry):
                return spread
        if admissible_points(q[None, :], r, size, geometry, OVERLAP_TOL)[0]:
            return q
        return self._search(p, geometry)

    def _point(self, point: object) -> np.ndarray:
        """A shapely point as an array, clamped into the walls' margin (GEOS may round
        an intersection with the paddock's edge an ulp outside)."""
        r, size = self.radius, self.size
        return np.clip(np.array([point.x, point.y]), r, size - r)  # type: ignore[attr-defined]

    def _fits(
        self,
        q: np.ndarray,
        others: np.ndarray,
        radii: np.ndarray,
        body: int,
        geometry: ObstacleGeometry,
    ) -> bool:
        """Whether ``body`` at ``q`` is admissible and clear of every other body."""
        if not admissible_points(q[None, :], self.radius, self.size, geometry, OVERLAP_TOL)[0]:
            return False
        gap = np.hypot(others[:, 0] - q[0], others[:, 1] - q[1]) - (self.radius + radii)
        gap[body] = np.inf
        return bool(gap.min() >= -OVERLAP_TOL)

    def _search(self, p: np.ndarray, geometry: ObstacleGeometry) -> np.ndarray | None:
        """The nearest admissible point of rings round ``p`` (every half radius out to the
        paddock's diagonal, 64 directions a ring), or None."""
        r, size = self.radius, self.size
        angles = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
        ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        step = max(0.5 * r, 0.05)
        for k in range(1, math.ceil(math.sqrt(2.0) * size / step) + 1):
            pts = np.asarray(p, dtype=float) + k * step * ring
            ok = admissible_points(pts, r, size, geometry, -DROP_CLEARANCE)
            if ok.any():
                return pts[np.flatnonzero(ok)[0]]
        return None


def clearing_moves(
    pos: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    scenario: Scenario,
    present: Sequence[Obstacle],
    obstacle: Obstacle,
    geometry: ObstacleGeometry,
) -> list[list[tuple[int, np.ndarray]]]:
    """Where each body must go when ``obstacle`` drops in among the obstacles ``present``
    (``pos``: (K, N+M, 2) every episode's bodies; ``geometry``: the planner's geometry
    with the new obstacle in place): per episode a list of (body, position).  Nothing is
    moved here; a :class:`ScenarioError` when some body has no free place.

    A body whose disc overlaps the new obstacle first tries the old push-out: the
    point ``DROP_CLEARANCE`` beyond the obstacle's nearest edge, clamped into the walls.
    Where that point is admissible (inside the walls' margin, the whole disc outside
    every obstacle) it is kept, so a drop that never left a body inside anything
    moves bodies as drops always did.  Any other body left overlapping an obstacle or
    a wall -- pushed into a neighbouring obstacle, clamped back under the new one by
    a wall, or already in one -- goes to the nearest free place (:class:`FreeRegion`).
    """
    model, size = scenario.model, scenario.paddock_size
    n, b_count = n_sheep, n_sheep + n_dogs
    need = intruding_bodies(
        pos, n, model.sheep_radius, model.dog_radius, size, geometry, OVERLAP_TOL
    )
    radii = np.where(np.arange(b_count) < n, model.sheep_radius, model.dog_radius)
    x0, y0, x1, y1 = obstacle.bounds()
    regions: dict[float, FreeRegion] = {}
    obstacles = [*present, obstacle]
    moves = []
    for e in range(pos.shape[0]):
        bodies = pos[e, :b_count]
        under = (  # only these can overlap the new obstacle (its box grown by a radius)
            (bodies[:, 0] >= x0 - radii)
            & (bodies[:, 0] <= x1 + radii)
            & (bodies[:, 1] >= y0 - radii)
            & (bodies[:, 1] <= y1 + radii)
        )
        pushed = {}
        for b in np.flatnonzero(under):
            radius = float(radii[b])
            if obstacle.contains(bodies[b], radius):
                q = obstacle.nearest_exterior(bodies[b].copy(), radius + DROP_CLEARANCE)
                pushed[int(b)] = np.clip(q, radius, size - radius)
        moves.append(
            free_place_moves(
                e, bodies, need[e], pushed, obstacles, geometry, regions, n_sheep, scenario
            )
        )
    return moves


def free_place_moves(
    e: int,
    pos: np.ndarray,
    need: np.ndarray,
    pushed: dict[int, np.ndarray],
    obstacles: Sequence[Obstacle],
    geometry: ObstacleGeometry,
    regions: dict[float, FreeRegion],
    n_sheep: int,
    scenario: Scenario,
    source: str = "add_obstacle",
) -> list[tuple[int, np.ndarray]]:
    """Episode ``e``'s moves: each body of ``pushed`` (body: its push-out point) goes
    there when that point is admissible, every other pushed or ``need``-marked body
    to the nearest free place among ``obstacles`` (``regions``: the free regions built
    so far, per radius)."""
    model, size, n = scenario.model, scenario.paddock_size, n_sheep
    radii = np.where(np.arange(len(pos)) < n, model.sheep_radius, model.dog_radius)
    final = pos.copy()
    out: list[tuple[int, np.ndarray]] = []
    for b in sorted(set(pushed) | {int(i) for i in np.flatnonzero(need)}):
        radius = float(radii[b])
        q = pushed.get(b)
        if (
            q is not None
            and not admissible_points(q[None, :], radius, size, geometry, OVERLAP_TOL)[0]
        ):
            q = None
        if q is None:
            if radius not in regions:
                regions[radius] = FreeRegion(obstacles, radius, size)
            q = regions[radius].place(pos[b], final, radii, b, geometry)
        if q is None:
            what, index = ("sheep", b) if b < n else ("dog", b - n)
            raise ScenarioError(
                source,
                "obstacle",
                f"leaves no free place for {what} {index} of episode {e} "
                f"(a body of radius {radius:g} m); nothing was changed",
            )
        final[b] = q
        out.append((b, q))
    return out
