"""Compiled 2D geometry shared by the stages: distances, clear segments, and keeping a
point out of obstacles and inside the walls.

Obstacles reach the kernels as flat arrays: ``circles`` (C, 3) rows of (x, y, radius);
polygon ``outline_verts`` with ``outline_start`` offsets (one outline per polygon, the
solid surface); and ``verts`` with ``piece_start`` offsets (the convex pieces of the
polygons, for segment tests).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .compiled import jit


class ObstacleGeometry(NamedTuple):
    """The obstacles as flat arrays for the kernels, with the dog planner's way-points
    and which pairs of them see each other (built by :func:`shepherd2d.dogs.planner_geometry`)."""

    verts: np.ndarray
    """(V, 2) vertices of the polygons' convex pieces."""
    piece_start: np.ndarray
    """(P + 1,) offsets of each convex piece in ``verts``."""
    circles: np.ndarray
    """(C, 3) circular obstacles: x, y, radius."""
    outline_verts: np.ndarray
    """(W, 2) vertices of the polygons' outlines (counter-clockwise)."""
    outline_start: np.ndarray
    """(Q + 1,) offsets of each outline in ``outline_verts``."""
    nodes: np.ndarray
    """(G, 2) way-points around the obstacles, with the dog's clearance."""
    vis: np.ndarray
    """(G, G) which way-points see each other with the dog's clearance."""


def empty_geometry() -> ObstacleGeometry:
    """Open ground: no obstacles, no way-points."""
    return ObstacleGeometry(
        verts=np.zeros((0, 2)),
        piece_start=np.zeros(1, dtype=np.int64),
        circles=np.zeros((0, 3)),
        outline_verts=np.zeros((0, 2)),
        outline_start=np.zeros(1, dtype=np.int64),
        nodes=np.zeros((0, 2)),
        vis=np.zeros((0, 0), dtype=np.bool_),
    )


@jit(inline="always")
def unit(x: float, y: float) -> tuple[float, float]:
    """(x, y) scaled to length 1; the zero vector stays zero."""
    norm = math.sqrt(x * x + y * y)
    if norm == 0.0:
        return 0.0, 0.0
    return x / norm, y / norm


@jit(inline="always")
def point_segment_distance(
    px: float, py: float, ax: float, ay: float, bx: float, by: float
) -> float:
    abx, aby = bx - ax, by - ay
    denom = abx * abx + aby * aby
    t = 0.0 if denom == 0.0 else ((px - ax) * abx + (py - ay) * aby) / denom
    t = min(1.0, max(0.0, t))
    return math.hypot(ax + t * abx - px, ay + t * aby - py)


@jit(inline="always")
def orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    """Twice the signed area of the triangle abc (positive when counter-clockwise)."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@jit()
def segment_distance(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float, dy: float
) -> float:
    """Shortest distance between the segments a-b and c-d (0 when they cross)."""
    o1 = orient(ax, ay, bx, by, cx, cy)
    o2 = orient(ax, ay, bx, by, dx, dy)
    o3 = orient(cx, cy, dx, dy, ax, ay)
    o4 = orient(cx, cy, dx, dy, bx, by)
    if o1 * o2 < 0.0 and o3 * o4 < 0.0:
        return 0.0
    return min(
        min(
            point_segment_distance(ax, ay, cx, cy, dx, dy),
            point_segment_distance(bx, by, cx, cy, dx, dy),
        ),
        min(
            point_segment_distance(cx, cy, ax, ay, bx, by),
            point_segment_distance(dx, dy, ax, ay, bx, by),
        ),
    )


@jit()
def inside_convex(px: float, py: float, verts: np.ndarray, start: int, stop: int) -> bool:
    for v in range(start, stop):
        w = v + 1 if v + 1 < stop else start
        if orient(verts[v, 0], verts[v, 1], verts[w, 0], verts[w, 1], px, py) < 0.0:
            return False
    return True


@jit()
def segment_clear(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    verts: np.ndarray,
    piece_start: np.ndarray,
    circles: np.ndarray,
    clearance: float,
) -> bool:
    """True when the segment a-b keeps at least ``clearance`` from every obstacle."""
    for c in range(circles.shape[0]):
        d = point_segment_distance(circles[c, 0], circles[c, 1], ax, ay, bx, by)
        if d < circles[c, 2] + clearance:
            return False
    for p in range(piece_start.shape[0] - 1):
        start, stop = piece_start[p], piece_start[p + 1]
        if inside_convex(ax, ay, verts, start, stop) or inside_convex(bx, by, verts, start, stop):
            return False
        for v in range(start, stop):
            w = v + 1 if v + 1 < stop else start
            d = segment_distance(ax, ay, bx, by, verts[v, 0], verts[v, 1], verts[w, 0], verts[w, 1])
            if d < clearance or (clearance == 0.0 and d == 0.0):
                return False
    return True


@jit()
def push_out(
    tx: float,
    ty: float,
    outline_verts: np.ndarray,
    outline_start: np.ndarray,
    circles: np.ndarray,
    clearance: float,
) -> tuple[float, float]:
    """Move a point out of (and ``clearance`` away from) every obstacle."""
    for _ in range(4):
        moved = False
        for c in range(circles.shape[0]):
            dx, dy = tx - circles[c, 0], ty - circles[c, 1]
            dist = math.hypot(dx, dy)
            need = circles[c, 2] + clearance
            if dist < need:
                ux, uy = (dx / dist, dy / dist) if dist > 0.0 else (1.0, 0.0)
                tx, ty = circles[c, 0] + ux * need, circles[c, 1] + uy * need
                moved = True
        for p in range(outline_start.shape[0] - 1):
            start, stop = outline_start[p], outline_start[p + 1]
            inside = False
            best, bx, by = 1e300, 0.0, 0.0
            for v in range(start, stop):
                w = v + 1 if v + 1 < stop else start
                x1, y1 = outline_verts[v, 0], outline_verts[v, 1]
                x2, y2 = outline_verts[w, 0], outline_verts[w, 1]
                if (y1 > ty) != (y2 > ty) and x1 + (ty - y1) * (x2 - x1) / (y2 - y1) > tx:
                    inside = not inside
                ex, ey = x2 - x1, y2 - y1
                den = ex * ex + ey * ey
                t = (
                    0.0
                    if den == 0.0
                    else min(1.0, max(0.0, ((tx - x1) * ex + (ty - y1) * ey) / den))
                )
                nx, ny = x1 + t * ex, y1 + t * ey
                d = math.hypot(nx - tx, ny - ty)
                if d < best:
                    best, bx, by = d, nx, ny
            if inside or best < clearance:
                if best > 0.0:
                    ux, uy = (bx - tx) / best, (by - ty) / best
                    if not inside:
                        ux, uy = -ux, -uy
                else:
                    ux, uy = 1.0, 0.0
                tx, ty = bx + ux * clearance, by + uy * clearance
                moved = True
        if not moved:
            break
    return tx, ty


@jit()
def keep_out(
    qx: float,
    qy: float,
    radius: float,
    size: float,
    outline_verts: np.ndarray,
    outline_start: np.ndarray,
    circles: np.ndarray,
) -> tuple[float, float]:
    """Nearest admissible position for a body of ``radius``: inside the walls and
    outside every obstacle (judged on the obstacles' outlines, not their convex
    pieces, whose shared inner edges are no surface)."""
    for _ in range(3):
        px, py = qx, qy
        if circles.shape[0] > 0 or outline_start.shape[0] > 1:
            qx, qy = push_out(qx, qy, outline_verts, outline_start, circles, radius)
        lo, hi = radius, size - radius
        qx, qy = min(hi, max(lo, qx)), min(hi, max(lo, qy))
        if qx == px and qy == py:
            break
    return qx, qy
