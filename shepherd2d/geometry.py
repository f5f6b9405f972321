"""Compiled 2D geometry shared by the stages: distances, clear segments, and keeping a
point out of obstacles and inside the walls.

Obstacles reach the kernels as flat arrays: ``circles`` (C, 3) rows of (x, y, radius);
polygon ``outline_verts`` with ``outline_start`` offsets (one outline per polygon, the
solid surface); and ``verts`` with ``piece_start`` offsets (the convex pieces of the
polygons, for segment tests).

Most bodies are far from every obstacle most of the time, so the geometry also carries a
*clearance grid*: per cell, a lower bound on how far any point of the cell lies from the
nearest obstacle.  :func:`push_out` and :func:`keep_out` look a point up there first and
return it untouched when the bound already exceeds the clearance asked for -- exactly what
the full test would return, at the cost of one lookup -- and :func:`segment_clear` skips
the pieces whose bounding box lies farther than the clearance from the segment's.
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
    piece_box: np.ndarray
    """(P, 4) bounding box (x0, y0, x1, y1) of each convex piece."""
    outline_box: np.ndarray
    """(Q, 4) bounding box of each outline."""
    clear: np.ndarray
    """(n, n) per cell (row j, column i) of side ``clear_cell``: a lower bound on the
    distance from any point of the cell to the nearest obstacle (0: it may touch one)."""
    clear_cell: float
    """Side of a clearance-grid cell (m)."""


CLEAR_CELLS = 128
"""Cells per side of the clearance grid (4 m on the 500 m paddock: most bodies look up a
bound well above their radius)."""
CLEAR_SLACK = 1e-6
"""Taken off every bound of the clearance grid (m), far above the rounding error of the
distances the full tests compute, so that a skipped test is one that would have passed."""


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
        piece_box=np.zeros((0, 4)),
        outline_box=np.zeros((0, 4)),
        clear=np.full((1, 1), np.inf),
        clear_cell=np.inf,
    )


@jit()
def piece_boxes(verts: np.ndarray, piece_start: np.ndarray) -> np.ndarray:
    """(P, 4) bounding box (x0, y0, x1, y1) of each convex piece."""
    boxes = np.zeros((piece_start.shape[0] - 1, 4))
    for p in range(piece_start.shape[0] - 1):
        s, e = piece_start[p], piece_start[p + 1]
        boxes[p, 0], boxes[p, 1] = verts[s:e, 0].min(), verts[s:e, 1].min()
        boxes[p, 2], boxes[p, 3] = verts[s:e, 0].max(), verts[s:e, 1].max()
    return boxes


@jit()
def outline_probe(
    tx: float, ty: float, outline_verts: np.ndarray, start: int, stop: int
) -> tuple[bool, float, float, float]:
    """One outline against the point (x, y): whether the point lies inside (crossing
    number), its distance to the outline and the nearest point on it -- the one test
    that :func:`push_out`, :func:`intrudes_arrays` and :func:`clearance_grid` share, so
    that they agree to the bit."""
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
        t = 0.0 if den == 0.0 else min(1.0, max(0.0, ((tx - x1) * ex + (ty - y1) * ey) / den))
        nx, ny = x1 + t * ex, y1 + t * ey
        d = math.hypot(nx - tx, ny - ty)
        if d < best:
            best, bx, by = d, nx, ny
    return inside, best, bx, by


@jit()
def clearance_grid(
    outline_verts: np.ndarray,
    outline_start: np.ndarray,
    circles: np.ndarray,
    size: float,
    cells: int,
) -> np.ndarray:
    """The (cells, cells) clearance grid over the paddock [0, size]^2: the distance from
    each cell's centre to the nearest obstacle surface, less half the cell's diagonal and
    ``CLEAR_SLACK`` (0 when the centre lies inside an obstacle or the bound goes below)."""
    h = size / cells
    half = h * math.sqrt(0.5)
    out = np.zeros((cells, cells))
    for j in range(cells):
        py = (j + 0.5) * h
        for i in range(cells):
            px = (i + 0.5) * h
            d = np.inf
            for c in range(circles.shape[0]):
                d = min(d, math.hypot(px - circles[c, 0], py - circles[c, 1]) - circles[c, 2])
            for p in range(outline_start.shape[0] - 1):
                inside, best, _, _ = outline_probe(
                    px, py, outline_verts, outline_start[p], outline_start[p + 1]
                )
                d = -1.0 if inside else min(d, best)
            out[j, i] = max(0.0, d - half - CLEAR_SLACK)
    return out


@jit(inline="always")
def far_from_obstacles(
    clear: np.ndarray, clear_cell: float, x: float, y: float, clearance: float
) -> bool:
    """True when the clearance grid shows (x, y) outside every obstacle and more than
    ``clearance`` from each; False means "run the full test".  (Arrays, not the
    geometry: numba passes a tuple of ten arrays to a function at ~100 ns a call.)"""
    fx, fy = x / clear_cell, y / clear_cell
    n = clear.shape[0]
    if not (0.0 <= fx < n and 0.0 <= fy < n):
        return False
    return clear[int(fy), int(fx)] > clearance


@jit(inline="always")
def admitted(
    clear: np.ndarray, clear_cell: float, x: float, y: float, radius: float, size: float
) -> bool:
    """True when a body of ``radius`` at (x, y) is certainly admissible -- inside the walls
    and, by the clearance grid, clear of every obstacle -- so :func:`keep_out` would
    return it unchanged; the hot loops test this before they call it.  (Two arrays, not
    the geometry: each array handed to even an inlined function costs a few ns, and this
    runs for every body every step.)"""
    lo, hi = radius, size - radius
    return lo <= x <= hi and lo <= y <= hi and far_from_obstacles(clear, clear_cell, x, y, radius)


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
    geo: ObstacleGeometry,
    clearance: float,
) -> bool:
    """True when the segment a-b keeps at least ``clearance`` from every obstacle."""
    verts, piece_start, circles, box = geo.verts, geo.piece_start, geo.circles, geo.piece_box
    for c in range(circles.shape[0]):
        d = point_segment_distance(circles[c, 0], circles[c, 1], ax, ay, bx, by)
        if d < circles[c, 2] + clearance:
            return False
    x0, x1 = min(ax, bx) - clearance, max(ax, bx) + clearance
    y0, y1 = min(ay, by) - clearance, max(ay, by) + clearance
    for p in range(piece_start.shape[0] - 1):
        if box[p, 0] > x1 or box[p, 2] < x0 or box[p, 1] > y1 or box[p, 3] < y0:
            continue  # farther than the clearance: no test below could fail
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
def intrudes(tx: float, ty: float, geo: ObstacleGeometry, clearance: float) -> bool:
    """True when (x, y) lies inside an obstacle or closer than ``clearance`` to one: the
    tests of :func:`push_out`'s first pass without its moves, so it says whether
    push_out would move the point, at a fraction of the cost."""
    return intrudes_arrays(
        tx,
        ty,
        geo.circles,
        geo.outline_verts,
        geo.outline_start,
        geo.outline_box,
        geo.clear,
        geo.clear_cell,
        clearance,
    )


@jit(inline="always")
def intrudes_arrays(
    tx: float,
    ty: float,
    circles: np.ndarray,
    outline_verts: np.ndarray,
    outline_start: np.ndarray,
    outline_box: np.ndarray,
    clear: np.ndarray,
    clear_cell: float,
    clearance: float,
) -> bool:
    """:func:`intrudes` on the geometry's arrays, inlined into loops that test many
    points (a call handing on the whole geometry costs more than the test)."""
    if far_from_obstacles(clear, clear_cell, tx, ty, clearance):
        return False
    for c in range(circles.shape[0]):
        if math.hypot(tx - circles[c, 0], ty - circles[c, 1]) < circles[c, 2] + clearance:
            return True
    for p in range(outline_start.shape[0] - 1):
        if (
            tx < outline_box[p, 0] - clearance
            or tx > outline_box[p, 2] + clearance
            or ty < outline_box[p, 1] - clearance
            or ty > outline_box[p, 3] + clearance
        ):
            continue
        inside, best, _, _ = outline_probe(
            tx, ty, outline_verts, outline_start[p], outline_start[p + 1]
        )
        if inside or best < clearance:
            return True
    return False


@jit()
def push_out(tx: float, ty: float, geo: ObstacleGeometry, clearance: float) -> tuple[float, float]:
    """Move a point out of (and ``clearance`` away from) every obstacle."""
    if far_from_obstacles(geo.clear, geo.clear_cell, tx, ty, clearance):
        return tx, ty
    outline_verts, outline_start, circles = geo.outline_verts, geo.outline_start, geo.circles
    box = geo.outline_box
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
            if (
                tx < box[p, 0] - clearance
                or tx > box[p, 2] + clearance
                or ty < box[p, 1] - clearance
                or ty > box[p, 3] + clearance
            ):
                continue  # outside the outline and farther than the clearance from it
            inside, best, bx, by = outline_probe(
                tx, ty, outline_verts, outline_start[p], outline_start[p + 1]
            )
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
    geo: ObstacleGeometry,
) -> tuple[float, float]:
    """Nearest admissible position for a body of ``radius``: inside the walls and
    outside every obstacle (judged on the obstacles' outlines, not their convex
    pieces, whose shared inner edges are no surface)."""
    for _ in range(3):
        px, py = qx, qy
        qx, qy = push_out(qx, qy, geo, radius)
        lo, hi = radius, size - radius
        qx, qy = min(hi, max(lo, qx)), min(hi, max(lo, qy))
        if qx == px and qy == py:
            break
    return qx, qy
