"""Stage 2, behaviours: where each dog goes this step.

A dog's behaviour (drive, collect or rest, chosen by the policy) gives it a target:
the driving point behind the GCM away from the goal, or the collecting point behind
the straggler away from the GCM (Strombom 2014); with obstacles in the way, away from the
flock's route waypoint (:mod:`.route`) instead of the goal.  Around obstacles the dog walks the
shortest visibility-graph path to that target; it holds still while a sheep is within
``stop_factor * r_a`` of it.  The planner's geometry is built here once per set of
obstacles (:func:`planner_geometry`) and only read by the per-step kernel.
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
    admitted,
    cached_pieces,
    clearance_grid,
    empty_geometry,
    grid_span,
    intrudes,
    intrudes_arrays,
    keep_out,
    obstacle_index,
    piece_boxes,
    point_index,
    push_out,
    segment_clear,
    unit,
)
from .kernel_params import (
    CLEARANCE_MARGIN,
    P_CLEAR_MARGIN,
    P_COLLECT_OFF,
    P_DELTA_S,
    P_DOG_R,
    P_DRIVE_OFF,
    P_E,
    P_GOAL_X,
    P_GOAL_Y,
    P_SIZE,
    P_STOP_R,
)
from .observation import DRIVE, REST
from .obstacles import CircleObstacle, Obstacle
from .random_streams import unit_random
from .route import RouteField, route_waypoint
from .scenario import Scenario

CIRCLE_NODES = 12
"""Way-points placed around each circular obstacle for the dog's planner."""

FLANK_ANGLES = 36
"""Candidate flank points tried each side of an inadmissible driving/collecting point
(every 180 / FLANK_ANGLES degrees round the flock, up to the opposite side)."""

FLANK_SIDE_BIAS = 0.05
"""Tie-break of the flank choice towards the side the dog already stands on (no flipping
between two equally good flanks, no walk through the flock)."""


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


@jit()
def admissible(
    tx: float,
    ty: float,
    lo: float,
    hi: float,
    has_obstacles: bool,
    geo: ObstacleGeometry,
    clearance: float,
) -> bool:
    """Whether a target lies in [lo, hi]^2 and ``clearance`` off every obstacle (where
    :func:`push_out` would leave it; called up to 2 FLANK_ANGLES times a step for a
    flank point, so it asks :func:`intrudes`, which moves nothing)."""
    if tx < lo or tx > hi or ty < lo or ty > hi:
        return False
    return not (has_obstacles and intrudes(tx, ty, geo, clearance))


@jit()
def flank_point(
    cx: float,
    cy: float,
    ux: float,
    uy: float,
    off: float,
    px: float,
    py: float,
    lo: float,
    hi: float,
    has_obstacles: bool,
    geo: ObstacleGeometry,
    clearance: float,
) -> tuple[bool, float, float]:
    """The admissible point c + off * rot(u) from which the dog's push best moves the
    flock (at c) along -u, the way the inadmissible point c + off * u would have.

    A push v = -rot(u) against a paddock wall the flock is close to (closer than the
    point's own reach) loses its component into that wall: the flock slides along it.
    Candidates every 180 / FLANK_ANGLES degrees both ways round c; the score is the
    remaining push along -u, plus ``FLANK_SIDE_BIAS`` times the alignment with the dog's
    own side of c.  None admissible: (False, ., .)."""
    near = off
    sx, sy = unit(px - cx, py - cy)
    circles, verts, start, box = geo.circles, geo.outline_verts, geo.outline_start, geo.outline_box
    clear, cell = geo.clear, geo.clear_cell
    best, bx, by, found = -1e300, cx, cy, False
    for q in range(1, 2 * FLANK_ANGLES + 1):
        sign = 1.0 if q % 2 == 1 else -1.0
        a = sign * math.pi * ((q + 1) // 2) / FLANK_ANGLES
        ca, sa = math.cos(a), math.sin(a)
        rx, ry = ca * ux - sa * uy, sa * ux + ca * uy
        tx, ty = cx + off * rx, cy + off * ry
        vx, vy = -rx, -ry
        if vx < 0.0 and cx - lo < near:
            vx = 0.0
        if vx > 0.0 and hi - cx < near:
            vx = 0.0
        if vy < 0.0 and cy - lo < near:
            vy = 0.0
        if vy > 0.0 and hi - cy < near:
            vy = 0.0
        score = -(vx * ux + vy * uy) + FLANK_SIDE_BIAS * (rx * sx + ry * sy)
        # Admissibility (the costly test) only matters for a candidate that would win.
        # (admissible(), spelt out: a call handing on the geometry costs more than the test)
        if (
            score > best
            and not (tx < lo or tx > hi or ty < lo or ty > hi)
            and not (
                has_obstacles
                and intrudes_arrays(tx, ty, circles, verts, start, box, clear, cell, clearance)
            )
        ):
            best, bx, by, found = score, tx, ty, True
    return found, bx, by


@jit()
def _no_closer(
    px: float, py: float, qx: float, qy: float, sheep: np.ndarray, n_sheep: int, stop_r: float
) -> bool:
    for i in range(n_sheep):
        dx, dy = sheep[i, 0] - px, sheep[i, 1] - py
        d2 = dx * dx + dy * dy
        if d2 < stop_r * stop_r:
            ex, ey = sheep[i, 0] - qx, sheep[i, 1] - qy
            if ex * ex + ey * ey < d2:
                return False
    return True


@jit()
def edge_round(
    px: float,
    py: float,
    hx: float,
    hy: float,
    step: float,
    sheep: np.ndarray,
    n_sheep: int,
    stop_r: float,
    near_i: int,
    wx: float,
    wy: float,
) -> tuple[float, float]:
    """The heading of a blocked dog bound for a flank point (see ``dog_displacements``)."""
    if _no_closer(px, py, px + step * hx, py + step * hy, sheep, n_sheep, stop_r):
        return hx, hy
    ax, ay = unit(px - sheep[near_i, 0], py - sheep[near_i, 1])
    tx, ty = -ay, ax
    if tx * (wx - px) + ty * (wy - py) < 0.0:
        tx, ty = ay, -ax
    if _no_closer(px, py, px + step * tx, py + step * ty, sheep, n_sheep, stop_r):
        return tx, ty
    return ax, ay


@jit()
def dog_displacements(
    pos: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    rng: np.ndarray,
    active: np.ndarray,
    behaviour: np.ndarray,
    collect_index: np.ndarray,
    drive_angle: np.ndarray,
    perceived: np.ndarray,
    gcm: np.ndarray,
    geo: ObstacleGeometry,
    route: RouteField,
    disp: np.ndarray,
    target: np.ndarray,
    waypoint: np.ndarray,
) -> None:
    """Each dog's desired displacement ``disp[k, N + j]`` for one step under its
    behaviour, with its target and next way-point (K, M, 2).

    With a route (obstacles, ``route`` on) the driving point lies behind the GCM on the
    line from the route's waypoint, and when the straggler cannot be pushed straight at
    the GCM the collecting point lies behind it on the line from its own waypoint; where
    those lines are clear the waypoint is the goal (the same floats), so the targets are
    exactly Strombom's.  ``drive_angle`` (K, M) turns a driving dog's point round the GCM
    by that angle (rad) off the line behind the flock; 0 is Strombom's point."""
    e_noise, delta_s = prm[P_E], prm[P_DELTA_S]
    stop_r, collect_off, drive_off = prm[P_STOP_R], prm[P_COLLECT_OFF], prm[P_DRIVE_OFF]
    gx, gy, size, dog_r = prm[P_GOAL_X], prm[P_GOAL_Y], prm[P_SIZE], prm[P_DOG_R]
    clearance = dog_r
    margin = prm[P_CLEAR_MARGIN]
    s_clear, s_cell = geo.clear, geo.clear_cell
    has_obstacles = geo.circles.shape[0] > 0 or geo.piece_start.shape[0] > 1
    use_route = has_obstacles and route.cells > 0
    for k in range(pos.shape[0]):
        if not active[k]:
            continue
        for j in range(n_dogs):
            b = n_sheep + j
            px, py = pos[k, b, 0], pos[k, b, 1]
            cx, cy = gcm[k, j, 0], gcm[k, j, 1]
            beh = behaviour[k, j]
            disp[k, b, 0] = 0.0
            disp[k, b, 1] = 0.0
            if beh == REST:
                target[k, j, 0], target[k, j, 1] = px, py
                waypoint[k, j, 0], waypoint[k, j, 1] = px, py
                continue
            straddle = False
            if beh == DRIVE and use_route:
                # A flock straddling an obstacle (its GCM inside it) cannot be driven: the
                # dog brings the sheep furthest from the GCM's nearer side round to it.
                qx, qy = push_out(cx, cy, geo, 0.0)
                straddle = qx != cx or qy != cy
            if straddle:
                qx, qy = push_out(cx, cy, geo, route.collect_clearance)
                s, best = 0, -1.0
                for i in range(n_sheep):
                    dx, dy = perceived[k, j, i, 0] - qx, perceived[k, j, i, 1] - qy
                    if dx * dx + dy * dy > best:
                        s, best = i, dx * dx + dy * dy
                fx, fy = perceived[k, j, s, 0], perceived[k, j, s, 1]
                ax, ay = next_waypoint(fx, fy, qx, qy, geo, clearance + margin)
                if ax == qx and ay == qy:
                    ax, ay = route_waypoint(route, geo, fx, fy, gx, gy)
                ux, uy = unit(fx - ax, fy - ay)
                bx, by, off = fx, fy, collect_off
            elif beh == DRIVE:
                ax, ay = gx, gy
                if use_route:
                    ax, ay = route_waypoint(route, geo, cx, cy, gx, gy)
                ux, uy = unit(cx - ax, cy - ay)
                turn = drive_angle[k, j]
                if turn != 0.0:
                    ca, sa = math.cos(turn), math.sin(turn)
                    ux, uy = ca * ux - sa * uy, sa * ux + ca * uy
                bx, by, off = cx, cy, drive_off
            else:
                s = collect_index[k, j]
                fx, fy = perceived[k, j, s, 0], perceived[k, j, s, 1]
                ux, uy = unit(fx - cx, fy - cy)
                if use_route and not segment_clear(fx, fy, cx, cy, geo, route.collect_clearance):
                    # Towards the flock round the obstacle: the first corner of the
                    # shortest path straggler -> GCM (the GCM moved out of the obstacle
                    # when the flock straddles it); no such path: along its own route.
                    qx, qy = push_out(cx, cy, geo, clearance + margin)
                    ax, ay = next_waypoint(fx, fy, qx, qy, geo, clearance + margin)
                    if ax == qx and ay == qy:
                        ax, ay = route_waypoint(route, geo, fx, fy, gx, gy)
                    ux, uy = unit(fx - ax, fy - ay)
                bx, by, off = fx, fy, collect_off
            tx, ty = bx + off * ux, by + off * uy
            lo, hi = dog_r, size - dog_r
            # Outside the paddock or in an obstacle: the flank point that still pushes the
            # flock (or straggler) the same way; none, or an admissible point: as before.
            flank = not admissible(
                tx,
                ty,
                lo,
                hi,
                has_obstacles,
                geo,
                clearance + margin,
            )
            if flank:
                flank, fx2, fy2 = flank_point(
                    bx,
                    by,
                    ux,
                    uy,
                    off,
                    px,
                    py,
                    lo + margin,
                    hi - margin,
                    has_obstacles,
                    geo,
                    clearance + 2.0 * margin,
                )
                if flank:
                    tx, ty = fx2, fy2
            tx, ty = min(hi, max(lo, tx)), min(hi, max(lo, ty))
            if has_obstacles:
                tx, ty = push_out(tx, ty, geo, clearance + margin)
                tx, ty = min(hi, max(lo, tx)), min(hi, max(lo, ty))
            target[k, j, 0], target[k, j, 1] = tx, ty
            wx, wy = tx, ty
            if has_obstacles:
                wx, wy = next_waypoint(px, py, tx, ty, geo, clearance)
            waypoint[k, j, 0], waypoint[k, j, 1] = wx, wy
            # Strombom: the dog holds still while a (perceived) sheep is within stop_r.
            blocked = False
            near_i, near_d2 = 0, np.inf
            for i in range(n_sheep):
                dx, dy = perceived[k, j, i, 0] - px, perceived[k, j, i, 1] - py
                d2 = dx * dx + dy * dy
                if d2 < near_d2:
                    near_i, near_d2 = i, d2
                if d2 < stop_r * stop_r:
                    blocked = True
                    if not flank:
                        break
            ex, ey = unit_random(rng, k)
            if blocked and not flank:
                continue
            dist = math.hypot(wx - px, wy - py)
            if dist == 0.0:
                continue
            hx, hy = unit((wx - px) / dist + e_noise * ex, (wy - py) / dist + e_noise * ey)
            step = min(delta_s, dist)
            if blocked:
                # On the way to a flank point the dog may still edge round the flock: a step
                # that takes it no closer to any sheep within stop_r, else along the nearest
                # sheep's tangent (the side of its target), else straight away from it.
                hx, hy = edge_round(
                    px, py, hx, hy, step, perceived[k, j], n_sheep, stop_r, near_i, wx, wy
                )
            qx, qy = px + step * hx, py + step * hy
            if not admitted(s_clear, s_cell, qx, qy, dog_r, size):
                qx, qy = keep_out(qx, qy, dog_r, size, geo)
            disp[k, b, 0], disp[k, b, 1] = qx - px, qy - py
