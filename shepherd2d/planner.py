"""The dog's path planner: a visibility graph of way-points round the obstacles and the
shortest path along it to the dog's target.

Built once per set of obstacles (:func:`planner_geometry`: convex pieces, outlines, the
obstacle index, the clearance grid and the graph) and only read by the per-step kernel of
:mod:`.dogs`, which asks :func:`next_waypoint` where to head for a target it cannot walk
to straight.  Its cost is about O(P log P) in the obstacle count P.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence

import numpy as np

from .compiled import jit
from .geometry import (
    CLEAR_CELLS,
    ObstacleGeometry,
    cached_pieces,
    clearance_grid,
    empty_geometry,
    grid_span,
    obstacle_index,
    piece_boxes,
    point_index,
    segment_clear,
)
from .kernel_params import CLEARANCE_MARGIN
from .obstacles import CircleObstacle, Obstacle
from .scenario import Scenario

CIRCLE_NODES = 12
"""Way-points placed around each circular obstacle for the dog's planner."""


DENSE_NODES = 300
"""Most way-points whose visibility graph is complete (every pair tested: the shipped
maps have at most a few dozen).  Beyond, the graph is sparse (:func:`sparse_pairs`): a
complete one would cost O(G^2) pairs to build and O(G^2) a plan."""

SPARSE_NEIGHBOURS = 16
"""Nearest way-points each way-point is paired with in a sparse graph (besides its
Delaunay neighbours)."""

INDEX_MIN_ITEMS = 32
"""Circles plus convex pieces from which the segment tests use the obstacle index."""

INDEX_MAX_CELLS = 128
"""Most cells per side of the obstacle index."""

INDEX_LIMIT = 4_000_000
"""Most entries of the obstacle index (cells its pieces' boxes meet); a coarser grid
is used above it."""

CLEAR_EXACT_MAX = 64
"""Obstacles up to which the clearance grid measures every obstacle over every cell;
beyond, each only over the cells within ``CLEAR_REACH_CELLS`` (or the route's clearance)
of it, which keeps the build linear in the obstacle count."""

CLEAR_REACH_CELLS = 8
"""How far (in clearance-grid cells) each obstacle is measured in a crowded paddock."""


def planner_geometry(obstacles: Sequence[Obstacle], scenario: Scenario) -> ObstacleGeometry:
    """Convex pieces, outlines, the obstacle index and the visibility graph of way-points
    for the dog's planner.  Its cost is about O(P log P) in the obstacle count P: the
    way-points are checked against the obstacles near them only, the clearance grid and
    the index are filled obstacle by obstacle over their neighbourhood, and a graph of
    more than ``DENSE_NODES`` way-points pairs each only with its neighbours."""
    if not obstacles:
        return empty_geometry()
    clearance = scenario.model.dog_radius
    offset = clearance + CLEARANCE_MARGIN
    verts, piece_start = [], [0]
    outline, outline_start = [], [0]
    circles, nodes = [], []
    for obstacle in obstacles:
        if isinstance(obstacle, CircleObstacle):
            circles.append((*obstacle.center, obstacle.radius))
            ring = (obstacle.radius + offset) / math.cos(math.pi / CIRCLE_NODES) + 0.01
            for q in range(CIRCLE_NODES):
                a = 2.0 * math.pi * (q + 0.5) / CIRCLE_NODES
                nodes.append(
                    (
                        obstacle.center[0] + ring * math.cos(a),
                        obstacle.center[1] + ring * math.sin(a),
                    )
                )
            continue
        for piece in cached_pieces(obstacle):
            verts.extend(piece)
            piece_start.append(len(verts))
        pts = np.asarray(obstacle.points)
        outline.extend(obstacle.points)
        outline_start.append(len(outline))
        count = len(pts)
        for v in range(count):
            prev, cur, nxt = pts[v - 1], pts[v], pts[(v + 1) % count]
            e1, e2 = cur - prev, nxt - cur
            if e1[0] * e2[1] - e1[1] * e2[0] <= 0:  # reflex corner: no use as a way-point
                continue
            n1 = np.array([e1[1], -e1[0]]) / np.linalg.norm(e1)
            n2 = np.array([e2[1], -e2[0]]) / np.linalg.norm(e2)
            bis = n1 + n2
            bis /= np.linalg.norm(bis)
            cos_half = max(float(np.dot(bis, n1)), 0.2)
            nodes.append(tuple(cur + bis * (offset / cos_half + 0.01)))
    size = scenario.paddock_size
    keep = _free_nodes(nodes, obstacles, clearance, size)
    verts_arr = np.asarray(verts, dtype=float).reshape(-1, 2)
    piece_arr = np.asarray(piece_start, dtype=np.int64)
    circles_arr = np.asarray(circles, dtype=float).reshape(-1, 3)
    nodes_arr = np.asarray(keep, dtype=float).reshape(-1, 2)
    outline_arr = np.asarray(outline, dtype=float).reshape(-1, 2)
    outline_start_arr = np.asarray(outline_start, dtype=np.int64)
    if len(obstacles) <= CLEAR_EXACT_MAX:
        reach = np.inf
    else:
        c = scenario.model.route_clearance_factor * scenario.f_n
        reach = max(CLEAR_REACH_CELLS * size / CLEAR_CELLS, c)
    piece_box = piece_boxes(verts_arr, piece_arr)
    geo = empty_geometry()._replace(
        verts=verts_arr,
        piece_start=piece_arr,
        circles=circles_arr,
        outline_verts=outline_arr,
        outline_start=outline_start_arr,
        nodes=nodes_arr,
        piece_box=piece_box,
        outline_box=piece_boxes(outline_arr, outline_start_arr),
        clear=clearance_grid(outline_arr, outline_start_arr, circles_arr, size, CLEAR_CELLS, reach),
        clear_cell=size / CLEAR_CELLS,
    )
    dense = len(nodes_arr) <= DENSE_NODES
    items = len(circles_arr) + len(piece_arr) - 1
    if items >= INDEX_MIN_ITEMS or not dense:
        cells = min(INDEX_MAX_CELLS, max(1, math.ceil(math.sqrt(items))))
        while True:  # at one cell the index holds each obstacle once
            start, listed, built = obstacle_index(circles_arr, piece_box, size, cells, INDEX_LIMIT)
            if built or cells == 1:
                break
            cells = max(1, cells // 2)
        geo = geo._replace(
            index_cells=cells, index_cell=size / cells, index_start=start, index_items=listed
        )
    if dense:
        return geo._replace(vis=visibility(nodes_arr, geo, clearance))
    node_start, node_items = point_index(nodes_arr, size, geo.index_cells)
    pairs = sparse_pairs(nodes_arr)
    seen = pairs[visible_pairs(nodes_arr, pairs, geo, clearance)]
    both = np.concatenate([seen, seen[:, ::-1]]).reshape(-1, 2)
    both = both[np.lexsort((both[:, 1], both[:, 0]))]
    counts = np.bincount(both[:, 0], minlength=len(nodes_arr))
    adj_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return geo._replace(
        node_start=node_start,
        node_items=node_items,
        adj_start=adj_start,
        adj=np.ascontiguousarray(both[:, 1], dtype=np.int64),
    )


def _free_nodes(
    nodes: list[tuple[float, float]],
    obstacles: Sequence[Obstacle],
    clearance: float,
    size: float,
) -> list[tuple[float, float]]:
    """The way-points inside the walls' margin and ``clearance`` off every obstacle.  Each
    is tested (``Obstacle.contains``) only against the obstacles whose box, grown by the
    clearance, holds it (shapely's STRtree finds them): the same answer as testing every
    obstacle, in O((G + P) log P)."""
    import shapely

    r = clearance
    inside = [r <= p[0] <= size - r and r <= p[1] <= size - r for p in nodes]
    if not nodes:
        return []
    pad = clearance + 1e-9  # a hair more: GEOS's rounding never loses a candidate
    boxes = [
        shapely.box(x0 - pad, y0 - pad, x1 + pad, y1 + pad)
        for x0, y0, x1, y1 in (o.bounds() for o in obstacles)
    ]
    tree = shapely.STRtree(boxes)
    node_idx, obstacle_idx = tree.query(shapely.points(np.asarray(nodes, dtype=float)))
    blocked = np.zeros(len(nodes), dtype=np.bool_)
    for v, o in zip(node_idx.tolist(), obstacle_idx.tolist(), strict=True):
        if inside[v] and not blocked[v] and obstacles[o].contains(np.asarray(nodes[v]), clearance):
            blocked[v] = True
    return [p for v, p in enumerate(nodes) if inside[v] and not blocked[v]]


def sparse_pairs(nodes: np.ndarray) -> np.ndarray:
    """(E, 2) candidate pairs (a < b) of a sparse visibility graph: each way-point with its
    ``SPARSE_NEIGHBOURS`` nearest, and the edges of the way-points' Delaunay triangulation
    (which reach across open ground, where the nearest are all on one side)."""
    from scipy.spatial import Delaunay, QhullError, cKDTree

    g = len(nodes)
    k = min(SPARSE_NEIGHBOURS + 1, g)
    _, near = cKDTree(nodes).query(nodes, k=k)
    near = np.asarray(near).reshape(g, k)
    pairs = [np.stack([np.repeat(np.arange(g), k - 1), near[:, 1:].reshape(-1)], axis=1)]
    try:
        simplices = Delaunay(nodes).simplices
    except (QhullError, ValueError):  # fewer than 3 distinct points, or all on a line
        simplices = np.zeros((0, 3), dtype=np.int64)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        pairs.append(simplices[:, [a, b]])
    out = np.concatenate(pairs).astype(np.int64)
    lo, hi = np.minimum(out[:, 0], out[:, 1]), np.maximum(out[:, 0], out[:, 1])
    keys = np.unique((lo * g + hi)[lo != hi])  # one int per pair: a 1-d sort
    return np.stack([keys // g, keys % g], axis=1)


@jit()
def visible_pairs(
    nodes: np.ndarray, pairs: np.ndarray, geo: ObstacleGeometry, clearance: float
) -> np.ndarray:
    """Which of ``pairs`` (E, 2) see each other with the dog's clearance."""
    out = np.zeros(pairs.shape[0], dtype=np.bool_)
    for e in range(pairs.shape[0]):
        a, b = pairs[e, 0], pairs[e, 1]
        out[e] = segment_clear(nodes[a, 0], nodes[a, 1], nodes[b, 0], nodes[b, 1], geo, clearance)
    return out


@jit()
def visibility(nodes: np.ndarray, geo: ObstacleGeometry, clearance: float) -> np.ndarray:
    """Which pairs of way-points see each other with the dog's clearance."""
    q = nodes.shape[0]
    vis = np.zeros((q, q), dtype=np.bool_)
    for a in range(q):
        for b in range(a + 1, q):
            ok = segment_clear(
                nodes[a, 0],
                nodes[a, 1],
                nodes[b, 0],
                nodes[b, 1],
                geo,
                clearance,
            )
            vis[a, b] = ok
            vis[b, a] = ok
    return vis


@jit()
def next_waypoint(
    sx: float, sy: float, tx: float, ty: float, geo: ObstacleGeometry, clearance: float
) -> tuple[float, float]:
    """First way-point of the shortest visibility-graph path from s to t (t itself when
    s sees t or no path reaches it): :func:`dense_waypoint` over a complete graph,
    :func:`sparse_waypoint` over a sparse one."""
    if geo.vis.shape[0] == geo.nodes.shape[0]:
        return dense_waypoint(sx, sy, tx, ty, geo, clearance)
    return sparse_waypoint(sx, sy, tx, ty, geo, clearance)


START_CANDIDATES = 24
"""Way-points near s a sparse plan tries as its first hop: the index cells round s are
widened until they hold at least this many (or the whole paddock)."""


@jit()
def start_candidates(sx: float, sy: float, geo: ObstacleGeometry) -> np.ndarray:
    """The way-points in the square of index cells round s, widened (doubling) until it
    holds ``START_CANDIDATES`` of them or the whole grid."""
    cells, h, start, items = geo.index_cells, geo.index_cell, geo.node_start, geo.node_items
    ci, _ = grid_span(sx, sx, h, cells)
    cj, _ = grid_span(sy, sy, h, cells)
    k = 1
    while True:
        i0, i1, j0, j1 = (
            max(0, ci - k),
            min(cells - 1, ci + k),
            max(0, cj - k),
            min(cells - 1, cj + k),
        )
        count = 0
        for j in range(j0, j1 + 1):
            count += start[j * cells + i1 + 1] - start[j * cells + i0]
        if count >= START_CANDIDATES or (
            i0 == 0 and j0 == 0 and i1 == cells - 1 and j1 == cells - 1
        ):
            break
        k *= 2
    out = np.empty(count, dtype=np.int64)
    n = 0
    for j in range(j0, j1 + 1):
        for e in range(start[j * cells + i0], start[j * cells + i1 + 1]):
            out[n] = items[e]
            n += 1
    return out


@jit()
def sparse_waypoint(
    sx: float, sy: float, tx: float, ty: float, geo: ObstacleGeometry, clearance: float
) -> tuple[float, float]:
    """First way-point of the shortest path from s to t over a sparse visibility graph
    (``adj``): A* with a binary heap, ordered by the path so far plus the straight
    distance left to t.  The first hop is one of :func:`start_candidates`, each entering
    the queue with its straight distance from s and tested (does s see it?) only when
    popped, as in :func:`dense_waypoint`; a settled way-point that sees t (with the
    dog's clearance) offers a whole path, and the search ends when no entry left can
    beat the best.  Cost: about O(E log G) over the part of the graph it reaches."""
    nodes, adj_start, adj = geo.nodes, geo.adj_start, geo.adj
    if segment_clear(sx, sy, tx, ty, geo, 0.0):
        return tx, ty
    q = nodes.shape[0]
    g = np.full(q, np.inf)  # shortest path from s found so far
    direct = np.full(q, np.inf)  # straight distance s -> v of an untested candidate
    first = np.full(q, -1, dtype=np.int64)
    done = np.zeros(q, dtype=np.bool_)
    heap = [(0.0, np.int64(0))]
    heap.pop()
    for v in start_candidates(sx, sy, geo):
        direct[v] = math.hypot(nodes[v, 0] - sx, nodes[v, 1] - sy)
        left = math.hypot(tx - nodes[v, 0], ty - nodes[v, 1])
        heapq.heappush(heap, (direct[v] + left, np.int64(v)))
    best_total, best_first = np.inf, -1
    while heap:
        key, u = heapq.heappop(heap)
        if key >= best_total:
            break
        if done[u]:
            continue
        left_u = math.hypot(tx - nodes[u, 0], ty - nodes[u, 1])
        if direct[u] < np.inf and not g[u] < direct[u]:
            # The optimistic entry of an untested first hop: test it now.
            seen = segment_clear(sx, sy, nodes[u, 0], nodes[u, 1], geo, 0.0)
            if seen:
                g[u], first[u] = direct[u], u
            direct[u] = np.inf
            if g[u] < np.inf:
                heapq.heappush(heap, (g[u] + left_u, u))
            continue
        if key > g[u] + left_u:
            continue  # stale: a shorter path to u was queued since
        done[u] = True
        direct[u] = np.inf
        if segment_clear(nodes[u, 0], nodes[u, 1], tx, ty, geo, clearance):
            total = g[u] + left_u
            if total < best_total:
                best_total, best_first = total, first[u]
        for e in range(adj_start[u], adj_start[u + 1]):
            v = adj[e]
            if done[v]:
                continue
            alt = g[u] + math.hypot(nodes[v, 0] - nodes[u, 0], nodes[v, 1] - nodes[u, 1])
            if alt < g[v]:
                g[v] = alt
                first[v] = first[u]
                heapq.heappush(heap, (alt + math.hypot(tx - nodes[v, 0], ty - nodes[v, 1]), v))
    if best_first < 0:
        return tx, ty
    return nodes[best_first, 0], nodes[best_first, 1]


@jit()
def dense_waypoint(
    sx: float, sy: float, tx: float, ty: float, geo: ObstacleGeometry, clearance: float
) -> tuple[float, float]:
    """First way-point of the shortest path from s to t over the complete visibility
    graph (``vis``).

    A* from s over the way-points (whose mutual visibility is precomputed), ordered by
    the path so far plus the straight distance left to t, which no path undercuts: the
    first settled way-point that sees t closes the search.  What depends on s and t is
    tested only for the way-points the search reaches: one s has not been tested against
    yet enters the queue with its straight distance from s (again no path is shorter);
    popped, it is tested, and kept when s sees it or left to the paths through other
    way-points when not.  Exact ties between equally long paths go to the one found
    first."""
    nodes, vis = geo.nodes, geo.vis
    if segment_clear(sx, sy, tx, ty, geo, 0.0):
        return tx, ty
    q = nodes.shape[0]
    if q == 0:
        return tx, ty
    # Three allocations, not seven: this runs for most dogs near an obstacle every step.
    work = np.empty((3, q))
    direct = work[0]  # straight distance s -> v (a path when s sees v)
    left = work[1]  # straight distance v -> t (no path from v is shorter)
    relaxed = work[2]  # shortest path through settled way-points
    first = np.full(q, -1, dtype=np.int64)  # its first way-point
    flags = np.zeros((3, q), dtype=np.bool_)
    tested, seen, done = flags[0], flags[1], flags[2]  # seen: s sees v (once tested)
    for v in range(q):
        direct[v] = math.hypot(nodes[v, 0] - sx, nodes[v, 1] - sy)
        left[v] = math.hypot(tx - nodes[v, 0], ty - nodes[v, 1])
        relaxed[v] = np.inf
    best_total, best_first = np.inf, -1
    while True:
        u, du, key_u = -1, np.inf, np.inf
        for v in range(q):
            if done[v]:
                continue
            g = relaxed[v]
            if (not tested[v] or seen[v]) and not relaxed[v] < direct[v]:
                g = direct[v]
            if g + left[v] < key_u:
                u, du, key_u = v, g, g + left[v]
        if u < 0 or key_u >= best_total:
            break
        if not tested[u]:
            tested[u] = True
            seen[u] = segment_clear(sx, sy, nodes[u, 0], nodes[u, 1], geo, 0.0)
            continue
        done[u] = True
        if seen[u] and not relaxed[u] < direct[u]:
            first[u] = u
        if segment_clear(nodes[u, 0], nodes[u, 1], tx, ty, geo, clearance):
            total = du + left[u]
            if total < best_total:
                best_total, best_first = total, first[u]
        for v in range(q):
            if vis[u, v] and not done[v]:
                alt = du + math.hypot(nodes[v, 0] - nodes[u, 0], nodes[v, 1] - nodes[u, 1])
                if alt < relaxed[v]:
                    relaxed[v] = alt
                    first[v] = first[u]
    if best_first < 0:
        return tx, ty
    return nodes[best_first, 0], nodes[best_first, 1]
