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

A paddock of many obstacles also gets an *obstacle index*: a uniform grid listing in each
cell the circles and pieces whose bounding box meets it.  A segment test then visits only
the obstacles listed in the cells the segment (grown by the clearance) crosses -- again the
same answer, since no other obstacle can fail the test.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from .compiled import jit
from .obstacles import PolygonObstacle


class ObstacleGeometry(NamedTuple):
    """The obstacles as flat arrays for the kernels, with the dog planner's way-points
    and which pairs of them see each other (built by
    :func:`shepherd2d.planner.planner_geometry`)."""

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
    index_cells: int
    """Cells per side of the obstacle index (0: no index, every test visits every
    obstacle -- the few obstacles of a hand-made map)."""
    index_cell: float
    """Side of an index cell (m)."""
    index_start: np.ndarray
    """(n n + 1,) offsets into ``index_items`` of each index cell (row j, column i at
    j n + i; a point beyond the paddock counts in the nearest edge cell)."""
    index_items: np.ndarray
    """The obstacles whose bounding box meets each index cell, in increasing order: a
    circle c as c, convex piece p as C + p."""
    node_start: np.ndarray
    """(n n + 1,) offsets into ``node_items`` of each index cell (sparse graphs only)."""
    node_items: np.ndarray
    """The way-points in each index cell, in increasing order (sparse graphs only)."""
    adj_start: np.ndarray
    """(G + 1,) offsets into ``adj`` of each way-point's neighbours when the graph is
    sparse (``vis`` is then (0, 0)); (1,) when ``vis`` holds the complete graph."""
    adj: np.ndarray
    """The way-points each way-point sees (sparse graph), in increasing order."""


@functools.lru_cache(maxsize=4096)
def cached_pieces(obstacle: PolygonObstacle) -> tuple[tuple[tuple[float, float], ...], ...]:
    """``obstacle.convex_pieces()``, decomposed once per obstacle (by value) rather than
    once per episode's space and again for the planner."""
    return tuple(tuple(piece) for piece in obstacle.convex_pieces())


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
        index_cells=0,
        index_cell=np.inf,
        index_start=np.zeros(1, dtype=np.int64),
        index_items=np.zeros(0, dtype=np.int64),
        node_start=np.zeros(1, dtype=np.int64),
        node_items=np.zeros(0, dtype=np.int64),
        adj_start=np.zeros(1, dtype=np.int64),
        adj=np.zeros(0, dtype=np.int64),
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


@jit(inline="always")
def grid_span(lo: float, hi: float, h: float, cells: int) -> tuple[int, int]:
    """The cells (of side ``h``, ``cells`` a side, from 0) that [lo, hi] meets, clamped
    into the grid (a NaN or infinite end reaches the grid's edge).  Every index, its
    obstacles' boxes and its queries alike, goes through this one monotone function of
    the coordinate, so a point of a box always falls in a cell the box was listed in."""
    top = cells * h
    if not lo > 0.0:
        a = 0
    elif lo >= top:
        a = cells - 1
    else:
        a = min(cells - 1, int(lo / h))
    if not hi < top:
        b = cells - 1
    elif hi <= 0.0:
        b = 0
    else:
        b = min(cells - 1, int(hi / h))
    return a, max(a, b)


@jit()
def clearance_grid(
    outline_verts: np.ndarray,
    outline_start: np.ndarray,
    circles: np.ndarray,
    size: float,
    cells: int,
    reach: float = np.inf,
) -> np.ndarray:
    """The (cells, cells) clearance grid over the paddock [0, size]^2: the distance from
    each cell's centre to the nearest obstacle surface, less half the cell's diagonal and
    ``CLEAR_SLACK`` (0 when the centre lies inside an obstacle or the bound goes below).

    Each obstacle is measured only over the cells within ``reach`` of its bounding box,
    and a cell farther than that from every obstacle gets ``reach`` for its distance (a
    lower bound still): O(obstacles x window) instead of O(obstacles x cells^2).  With
    the default infinite reach every obstacle is measured everywhere."""
    h = size / cells
    half = h * math.sqrt(0.5)
    d = np.full((cells, cells), reach)
    for c in range(circles.shape[0]):
        cx, cy, r = circles[c, 0], circles[c, 1], circles[c, 2]
        i0, i1 = grid_span(cx - r - reach - half, cx + r + reach + half, h, cells)
        j0, j1 = grid_span(cy - r - reach - half, cy + r + reach + half, h, cells)
        for j in range(j0, j1 + 1):
            py = (j + 0.5) * h
            for i in range(i0, i1 + 1):
                px = (i + 0.5) * h
                d[j, i] = min(d[j, i], math.hypot(px - cx, py - cy) - r)
    for p in range(outline_start.shape[0] - 1):
        s, e = outline_start[p], outline_start[p + 1]
        x0, x1 = outline_verts[s:e, 0].min(), outline_verts[s:e, 0].max()
        y0, y1 = outline_verts[s:e, 1].min(), outline_verts[s:e, 1].max()
        i0, i1 = grid_span(x0 - reach - half, x1 + reach + half, h, cells)
        j0, j1 = grid_span(y0 - reach - half, y1 + reach + half, h, cells)
        for j in range(j0, j1 + 1):
            py = (j + 0.5) * h
            for i in range(i0, i1 + 1):
                px = (i + 0.5) * h
                inside, best, _, _ = outline_probe(px, py, outline_verts, s, e)
                d[j, i] = -1.0 if inside else min(d[j, i], best)
    out = np.zeros((cells, cells))
    for j in range(cells):
        for i in range(cells):
            out[j, i] = max(0.0, d[j, i] - half - CLEAR_SLACK)
    return out


@jit()
def obstacle_index(
    circles: np.ndarray, piece_box: np.ndarray, size: float, cells: int, limit: int
) -> tuple[np.ndarray, np.ndarray, bool]:
    """The uniform grid over the paddock (``cells`` a side) listing in each cell the
    obstacles whose bounding box meets it: (start, items, built).  Not built (False)
    when it would hold more than ``limit`` entries (huge overlapping pieces)."""
    h = size / cells
    n_c = circles.shape[0]
    count = np.zeros(cells * cells + 1, dtype=np.int64)
    total = 0
    for item in range(n_c + piece_box.shape[0]):
        if item < n_c:
            cx, cy, r = circles[item, 0], circles[item, 1], circles[item, 2]
            x0, y0, x1, y1 = cx - r, cy - r, cx + r, cy + r
        else:
            p = item - n_c
            x0, y0, x1, y1 = piece_box[p, 0], piece_box[p, 1], piece_box[p, 2], piece_box[p, 3]
        i0, i1 = grid_span(x0, x1, h, cells)
        j0, j1 = grid_span(y0, y1, h, cells)
        total += (i1 - i0 + 1) * (j1 - j0 + 1)
        if total > limit:
            return np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64), False
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                count[j * cells + i + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    items = np.zeros(start[-1], dtype=np.int64)
    for item in range(n_c + piece_box.shape[0]):
        if item < n_c:
            cx, cy, r = circles[item, 0], circles[item, 1], circles[item, 2]
            x0, y0, x1, y1 = cx - r, cy - r, cx + r, cy + r
        else:
            p = item - n_c
            x0, y0, x1, y1 = piece_box[p, 0], piece_box[p, 1], piece_box[p, 2], piece_box[p, 3]
        i0, i1 = grid_span(x0, x1, h, cells)
        j0, j1 = grid_span(y0, y1, h, cells)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                u = j * cells + i
                items[fill[u]] = item
                fill[u] += 1
    return start, items, True


@jit()
def point_index(pts: np.ndarray, size: float, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """The points (way-points) in each cell of the index grid: (start, items)."""
    h = size / cells
    count = np.zeros(cells * cells + 1, dtype=np.int64)
    cell_of = np.zeros(pts.shape[0], dtype=np.int64)
    for v in range(pts.shape[0]):
        i, _ = grid_span(pts[v, 0], pts[v, 0], h, cells)
        j, _ = grid_span(pts[v, 1], pts[v, 1], h, cells)
        cell_of[v] = j * cells + i
        count[cell_of[v] + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    items = np.zeros(pts.shape[0], dtype=np.int64)
    for v in range(pts.shape[0]):
        items[fill[cell_of[v]]] = v
        fill[cell_of[v]] += 1
    return start, items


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


@jit(inline="always")
def _circle_blocks(
    ax: float, ay: float, bx: float, by: float, circles: np.ndarray, c: int, clearance: float
) -> bool:
    """Whether circle ``c`` comes closer than ``clearance`` to the segment a-b."""
    d = point_segment_distance(circles[c, 0], circles[c, 1], ax, ay, bx, by)
    return d < circles[c, 2] + clearance


@jit(inline="always")
def _piece_blocks(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    verts: np.ndarray,
    piece_start: np.ndarray,
    box: np.ndarray,
    p: int,
    clearance: float,
) -> bool:
    """Whether convex piece ``p`` comes closer than ``clearance`` to the segment a-b (or
    touches it, with no clearance)."""
    x0, x1 = min(ax, bx) - clearance, max(ax, bx) + clearance
    y0, y1 = min(ay, by) - clearance, max(ay, by) + clearance
    if box[p, 0] > x1 or box[p, 2] < x0 or box[p, 1] > y1 or box[p, 3] < y0:
        return False  # farther than the clearance: no test below could fail
    start, stop = piece_start[p], piece_start[p + 1]
    if inside_convex(ax, ay, verts, start, stop) or inside_convex(bx, by, verts, start, stop):
        return True
    for v in range(start, stop):
        w = v + 1 if v + 1 < stop else start
        d = segment_distance(ax, ay, bx, by, verts[v, 0], verts[v, 1], verts[w, 0], verts[w, 1])
        if d < clearance or (clearance == 0.0 and d == 0.0):
            return True
    return False


@jit(inline="always")
def row_span(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    j: int,
    h: float,
    cells: int,
    clearance: float,
) -> tuple[int, int]:
    """The columns of index row ``j`` holding every point within ``clearance`` of the
    segment a-b in that row ((1, 0) when none): the segment clipped to the row's slab
    grown by the clearance (an edge row's slab reaches to infinity, as points beyond the
    paddock count in the edge cells, and a hair more for rounding), its x-range grown by
    the clearance."""
    pad = 1e-7 * h  # a point on a row's edge may round into either row
    ylo = -np.inf if j == 0 else j * h - clearance - pad
    yhi = np.inf if j == cells - 1 else (j + 1) * h + clearance + pad
    t0, t1 = 0.0, 1.0
    dy = by - ay
    if dy == 0.0:
        if ay < ylo or ay > yhi:
            return 1, 0
    else:
        ta, tb = (ylo - ay) / dy, (yhi - ay) / dy
        t0, t1 = max(0.0, min(ta, tb)), min(1.0, max(ta, tb))
        if t0 > t1:
            return 1, 0
    xa, xb = ax + t0 * (bx - ax), ax + t1 * (bx - ax)
    return grid_span(min(xa, xb) - clearance - pad, max(xa, xb) + clearance + pad, h, cells)


@jit(inline="always")
def near2(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Squared distance from p to the segment a-b."""
    abx, aby = bx - ax, by - ay
    den = abx * abx + aby * aby
    t = 0.0 if den == 0.0 else min(1.0, max(0.0, ((px - ax) * abx + (py - ay) * aby) / den))
    dx, dy = ax + t * abx - px, ay + t * aby - py
    return dx * dx + dy * dy


@jit(inline="always")
def circle_near(
    ax: float, ay: float, bx: float, by: float, circles: np.ndarray, q: int, c: float
) -> bool:
    """Whether circle ``q`` comes closer than c to the segment a-b."""
    r = circles[q, 2] + c
    return near2(circles[q, 0], circles[q, 1], ax, ay, bx, by) < r * r


@jit(inline="always")
def piece_near(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    verts: np.ndarray,
    piece_start: np.ndarray,
    boxes: np.ndarray,
    p: int,
    c: float,
) -> bool:
    """Whether convex piece ``p`` crosses the segment a-b or comes closer than c to it."""
    c2 = c * c
    x0, x1 = min(ax, bx) - c, max(ax, bx) + c
    y0, y1 = min(ay, by) - c, max(ay, by) + c
    if boxes[p, 0] > x1 or boxes[p, 2] < x0 or boxes[p, 1] > y1 or boxes[p, 3] < y0:
        return False
    start, stop = piece_start[p], piece_start[p + 1]
    for v in range(start, stop):
        w = v + 1 if v + 1 < stop else start
        cx, cy, dx, dy = verts[v, 0], verts[v, 1], verts[w, 0], verts[w, 1]
        o1, o2 = orient(ax, ay, bx, by, cx, cy), orient(ax, ay, bx, by, dx, dy)
        o3, o4 = orient(cx, cy, dx, dy, ax, ay), orient(cx, cy, dx, dy, bx, by)
        if o1 * o2 < 0.0 and o3 * o4 < 0.0:
            return True
        if (
            near2(ax, ay, cx, cy, dx, dy) < c2
            or near2(bx, by, cx, cy, dx, dy) < c2
            or near2(cx, cy, ax, ay, bx, by) < c2
            or near2(dx, dy, ax, ay, bx, by) < c2
        ):
            return True
    return inside_convex(ax, ay, verts, start, stop) or inside_convex(bx, by, verts, start, stop)


@jit(inline="always")
def _item_blocks(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    verts: np.ndarray,
    piece_start: np.ndarray,
    boxes: np.ndarray,
    circles: np.ndarray,
    item: int,
    clearance: float,
    squared: bool,
) -> bool:
    """Whether obstacle ``item`` (circles first, then convex pieces) comes closer than
    ``clearance`` to the segment a-b, by the exact distances (:func:`_circle_blocks`,
    :func:`_piece_blocks`) or the planner's squared ones (:func:`circle_near`,
    :func:`piece_near`)."""
    n_c = circles.shape[0]
    if item < n_c:
        if squared:
            return circle_near(ax, ay, bx, by, circles, item, clearance)
        return _circle_blocks(ax, ay, bx, by, circles, item, clearance)
    if squared:
        return piece_near(ax, ay, bx, by, verts, piece_start, boxes, item - n_c, clearance)
    return _piece_blocks(ax, ay, bx, by, verts, piece_start, boxes, item - n_c, clearance)


@jit()
def walk_clear(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    verts: np.ndarray,
    piece_start: np.ndarray,
    boxes: np.ndarray,
    circles: np.ndarray,
    clearance: float,
    cells: int,
    h: float,
    start: np.ndarray,
    items: np.ndarray,
    squared: bool,
) -> bool:
    """True when the segment a-b keeps at least ``clearance`` from every obstacle: the one
    walk over the obstacle index (``cells`` a side of ``h``, CSR ``start``/``items``; 0
    cells: every obstacle is tested), for both the exact test and the planner's
    (``squared``, see :func:`_item_blocks`).  With an index only the obstacles listed in
    the cells the segment (grown by the clearance) crosses are tested -- the same answer:
    no other can fail its test."""
    if cells == 0:
        for item in range(circles.shape[0] + piece_start.shape[0] - 1):
            if _item_blocks(
                ax, ay, bx, by, verts, piece_start, boxes, circles, item, clearance, squared
            ):
                return False
        return True
    pad = 1e-7 * h
    j0, j1 = grid_span(min(ay, by) - clearance - pad, max(ay, by) + clearance + pad, h, cells)
    for j in range(j0, j1 + 1):
        i0, i1 = row_span(ax, ay, bx, by, j, h, cells, clearance)
        for i in range(i0, i1 + 1):
            u = j * cells + i
            for e in range(start[u], start[u + 1]):
                if _item_blocks(
                    ax, ay, bx, by, verts, piece_start, boxes, circles, items[e], clearance,
                    squared,
                ):  # fmt: skip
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
    """True when the segment a-b keeps at least ``clearance`` from every obstacle (the
    exact distances; :func:`walk_clear` over the geometry's index)."""
    return walk_clear(
        ax,
        ay,
        bx,
        by,
        geo.verts,
        geo.piece_start,
        geo.piece_box,
        geo.circles,
        clearance,
        geo.index_cells,
        geo.index_cell,
        geo.index_start,
        geo.index_items,
        False,
    )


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


KEEP_OUT_TOL = 1e-9
"""How far (m) a position :func:`keep_out` returns may reach into an obstacle (rounding):
a result of its alternating projections deeper than this is replaced by the search."""
SEARCH_DIRECTIONS = 64
"""Directions of each ring of :func:`nearest_admissible`'s search."""


@jit(inline="always")
def admissible_at(
    x: float,
    y: float,
    radius: float,
    size: float,
    geo: ObstacleGeometry,
    tolerance: float = KEEP_OUT_TOL,
) -> bool:
    """Inside [radius, size - radius]^2 and at most ``tolerance`` into an obstacle."""
    lo, hi = radius, size - radius
    if not (lo <= x <= hi and lo <= y <= hi):
        return False
    return not intrudes(x, y, geo, radius - tolerance)


@jit()
def nearest_admissible(
    ox: float, oy: float, radius: float, size: float, geo: ObstacleGeometry
) -> tuple[float, float]:
    """An admissible position for a body of ``radius`` near (ox, oy) where projecting
    onto walls and obstacles in turn does not get there (a body wedged between a wall
    and an obstacle that reaches past it, or in the crease of two obstacles): rings of
    ``SEARCH_DIRECTIONS`` points every quarter radius outward, the first admissible one,
    then bisection towards (ox, oy) along that ray to the region's edge.  Nothing
    admissible in the paddock: (ox, oy) clamped into the walls."""
    step = max(0.25 * radius, 0.01)
    lo, hi = radius, size - radius
    rings = math.ceil(math.sqrt(2.0) * size / step) + 1
    for k in range(1, rings + 1):
        d = k * step
        for q in range(SEARCH_DIRECTIONS):
            a = 2.0 * math.pi * q / SEARCH_DIRECTIONS
            ux, uy = math.cos(a), math.sin(a)
            x, y = ox + d * ux, oy + d * uy
            if not admissible_at(x, y, radius, size, geo, 0.0):
                continue
            inner, outer = d - step, d  # the ring inside had nothing admissible this way
            for _ in range(40):
                mid = 0.5 * (inner + outer)
                if admissible_at(ox + mid * ux, oy + mid * uy, radius, size, geo, 0.0):
                    outer = mid
                else:
                    inner = mid
            return ox + outer * ux, oy + outer * uy
    return min(hi, max(lo, ox)), min(hi, max(lo, oy))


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
    pieces, whose shared inner edges are no surface).  Projections onto the obstacles
    and the walls in turn; where they do not reach an admissible point (to
    ``KEEP_OUT_TOL``), :func:`nearest_admissible` searches for one."""
    ox, oy = qx, qy
    for _ in range(3):
        px, py = qx, qy
        qx, qy = push_out(qx, qy, geo, radius)
        lo, hi = radius, size - radius
        qx, qy = min(hi, max(lo, qx)), min(hi, max(lo, qy))
        if qx == px and qy == py:
            break
    if admissible_at(qx, qy, radius, size, geo, KEEP_OUT_TOL):
        return qx, qy
    return nearest_admissible(ox, oy, radius, size, geo)


@jit()
def keep_out_from(
    qx: float,
    qy: float,
    ax: float,
    ay: float,
    radius: float,
    size: float,
    geo: ObstacleGeometry,
) -> tuple[float, float]:
    """:func:`keep_out` for a body that moved from the admissible position (ax, ay) to
    (qx, qy): the same answer wherever the projections reach an admissible point.  Where
    they do not, the nearer to (qx, qy) of the ring search's point and the last admissible
    point on the way from (ax, ay) towards (qx, qy) (bisection), so that putting a body
    back never moves it further than it came: a ring can miss a sliver of room (a body
    pressed between a wall and an obstacle that reaches past it) that the way in crossed."""
    px, py = qx, qy
    for _ in range(3):
        sx, sy = px, py
        px, py = push_out(px, py, geo, radius)
        lo, hi = radius, size - radius
        px, py = min(hi, max(lo, px)), min(hi, max(lo, py))
        if px == sx and py == sy:
            break
    if admissible_at(px, py, radius, size, geo, KEEP_OUT_TOL):
        return px, py
    rx, ry = nearest_admissible(qx, qy, radius, size, geo)
    if not admissible_at(ax, ay, radius, size, geo, KEEP_OUT_TOL):
        return rx, ry
    inner, outer = 0.0, 1.0  # admissible at the start (t = 0), not at the end (t = 1)
    for _ in range(50):
        mid = 0.5 * (inner + outer)
        if admissible_at(ax + mid * (qx - ax), ay + mid * (qy - ay), radius, size, geo, 0.0):
            inner = mid
        else:
            outer = mid
    bx, by = ax + inner * (qx - ax), ay + inner * (qy - ay)
    if math.hypot(bx - qx, by - qy) < math.hypot(rx - qx, ry - qy):
        return bx, by
    return rx, ry


@jit()
def intruding_bodies(
    pos: np.ndarray,
    n_sheep: int,
    sheep_r: float,
    dog_r: float,
    size: float,
    geo: ObstacleGeometry,
    tolerance: float,
) -> np.ndarray:
    """(K, B) mask of the bodies (sheep, then dogs) whose disc reaches more than
    ``tolerance`` into an obstacle or beyond the walls' margin [r, size - r]: the bodies a
    drop must move.  (The tolerance absorbs the rounding of :func:`keep_out`, which
    leaves a body exactly its radius off a surface.)"""
    out = np.zeros((pos.shape[0], pos.shape[1]), dtype=np.bool_)
    for k in range(pos.shape[0]):
        for b in range(pos.shape[1]):
            radius = sheep_r if b < n_sheep else dog_r
            x, y = pos[k, b, 0], pos[k, b, 1]
            lo, hi = radius - tolerance, size - radius + tolerance
            inside = lo <= x <= hi and lo <= y <= hi
            out[k, b] = not inside or intrudes(x, y, geo, radius - tolerance)
    return out


@jit()
def admissible_points(
    pts: np.ndarray, radius: float, size: float, geo: ObstacleGeometry, tolerance: float
) -> np.ndarray:
    """(n,) whether a body of ``radius`` at each of ``pts`` (n, 2) lies inside the walls'
    margin [radius, size - radius] with its whole disc outside every obstacle (reaching
    at most ``tolerance`` into one): the test a body moved by a drop must pass."""
    out = np.zeros(pts.shape[0], dtype=np.bool_)
    lo, hi = radius, size - radius
    for i in range(pts.shape[0]):
        x, y = pts[i, 0], pts[i, 1]
        if lo <= x <= hi and lo <= y <= hi:
            out[i] = not intrudes(x, y, geo, radius - tolerance)
    return out
