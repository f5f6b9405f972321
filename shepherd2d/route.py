"""The flock's route to the goal around obstacles (part of stage 2, behaviours).

Once per set of obstacles (:func:`build_route`, rebuilt when one is added or removed) the
paddock is cut into a grid of ``ROUTE_CELLS`` x ``ROUTE_CELLS`` cells (side L / 100: 5 m on
the 500 m paddock).  A cell is *free* when its centre keeps the clearance
c = ``route_clearance_factor`` * f_N from every obstacle (the flock's own radius: a 60 m gap
leaves a 30 m corridor, a 10 m gap none); the paddock walls are not inflated, since the goal
sits in a corner.  An any-angle Dijkstra (Theta*: 8 neighbours, and a cell takes its
neighbour's parent whenever it sees it in a clear straight line) from the goal region gives
every free cell its geodesic distance to the goal and a shortest path; the cell's
*waypoint* is the farthest point along that path still in clear line of sight of the cell's
centre (vertex by vertex, then bisection on the first hidden leg).  Cells inside the
inflated zone take the waypoint of the nearest free cell (reached without crossing a solid
obstacle where possible).  Free cells the goal cannot be reached from (cut off) get a
*partial route*: the path to the cell of their own connected part nearest the goal, and
from that cell the point towards the goal as far as it is visible.

A step then only looks the waypoint up (:func:`route_waypoint`, O(1)); when the straight
segment to the goal is clear with clearance c it returns the goal itself, the same floats,
so in open ground the dogs behave bit for bit as without a route.
"""

from __future__ import annotations

import heapq
import math
from typing import NamedTuple

import numpy as np

from .compiled import jit
from .geometry import (
    ObstacleGeometry,
    segment_clear,
    walk_clear,
)
from .scenario import Scenario

ROUTE_CELLS = 100
"""Cells per side of the route grid: side L / 100, 5 m on the 500 m paddock (a third of
f_N = 14.7 m, so the 30 m corridor left in wall_gap's inflated gap is six cells wide) and
10 000 cells, which plan in a few milliseconds."""

BISECTIONS = 8
"""Bisection steps when the waypoint lies part-way along a hidden leg of the path."""

ROOT_GOAL = -1
"""Parent of a cell whose path leads straight to the goal point."""
ROOT_SELF = -3
"""Parent of the root of a partial route (a cut-off cell nearest the goal)."""
NO_PARENT = -2


class RouteField(NamedTuple):
    """The route grid as flat arrays for the kernels; ``cells == 0``: no route (the
    straight line to the goal everywhere)."""

    cells: int
    """Cells per side (n); cell (i, j) covers [i h, (i+1) h) x [j h, (j+1) h), index j n + i."""
    cell: float
    """Side h of a cell (m)."""
    clearance: float
    """c: how far the flock's route keeps from obstacles (m)."""
    collect_clearance: float
    """Clearance of the straggler-to-GCM test for collecting around obstacles (m)."""
    waypoint: np.ndarray
    """(n n, 2) where the flock in each cell heads for."""
    dist: np.ndarray
    """(n n,) geodesic distance to the goal (m); a cut-off cell: its partial route plus the
    straight line from that route's end to the goal."""
    reach: np.ndarray
    """(n n,) whether the goal can be reached from the cell (False: a partial route)."""
    free: np.ndarray
    """(n n,) whether the cell's centre is outside the obstacles inflated by c."""


def empty_route() -> RouteField:
    """No route: dogs drive straight at the goal."""
    return RouteField(
        cells=0,
        cell=1.0,
        clearance=0.0,
        collect_clearance=0.0,
        waypoint=np.zeros((0, 2)),
        dist=np.zeros(0),
        reach=np.zeros(0, dtype=np.bool_),
        free=np.zeros(0, dtype=np.bool_),
    )


def route_clearances(scenario: Scenario) -> tuple[float, float]:
    """c = route_clearance_factor * f_N, and half of it for the straggler test."""
    c = scenario.model.route_clearance_factor * scenario.f_n
    return c, 0.5 * c


def build_route(geo: ObstacleGeometry, scenario: Scenario) -> RouteField:
    """The route of ``scenario``'s flock around the obstacles of ``geo`` (no route without
    obstacles, or when the model's ``route`` is off)."""
    has_obstacles = geo.circles.shape[0] > 0 or geo.piece_start.shape[0] > 1
    if not scenario.model.route or not has_obstacles:
        return empty_route()
    c, c_collect = route_clearances(scenario)
    n = ROUTE_CELLS
    h = scenario.paddock_size / n
    gx, gy = scenario.goal
    waypoint, dist, reach, free = plan_route(
        geo.verts,
        geo.piece_start,
        geo.piece_box,
        geo.circles,
        n,
        h,
        gx,
        gy,
        scenario.goal_radius,
        c,
        (geo.index_cells, geo.index_cell, geo.index_start, geo.index_items),
    )
    return RouteField(
        cells=n,
        cell=h,
        clearance=c,
        collect_clearance=c_collect,
        waypoint=waypoint,
        dist=dist,
        reach=reach,
        free=free,
    )


@jit()
def clear_line(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    verts: np.ndarray,
    piece_start: np.ndarray,
    boxes: np.ndarray,
    circles: np.ndarray,
    c: float,
    index: tuple[int, float, np.ndarray, np.ndarray],
) -> bool:
    """:func:`geometry.segment_clear` for the planner (c > 0): pieces whose box lies
    farther than c from the segment's are skipped, distances compared squared; with an
    obstacle ``index`` (cells a side, cell side, start, items, as the geometry carries
    it; 0 cells: none) only the obstacles listed along the segment are tested (the one
    walk of :func:`geometry.walk_clear`)."""
    cells, h, start, items = index
    return walk_clear(
        ax, ay, bx, by, verts, piece_start, boxes, circles, c, cells, h, start, items, True
    )


@jit()
def _theta_star(
    seeds: np.ndarray,
    free: np.ndarray,
    n: int,
    h: float,
    gx: float,
    gy: float,
    verts: np.ndarray,
    piece_start: np.ndarray,
    boxes: np.ndarray,
    circles: np.ndarray,
    c: float,
    g: np.ndarray,
    parent: np.ndarray,
    index: tuple[int, float, np.ndarray, np.ndarray],
) -> None:
    """Any-angle Dijkstra over the free cells from ``seeds`` (their ``g`` and ``parent``
    already set); fills ``g`` and ``parent`` of every cell reached."""
    closed = np.zeros(n * n, dtype=np.bool_)
    heap = [(0.0, np.int64(0))]
    heap.pop()
    for s in seeds:
        heapq.heappush(heap, (g[s], np.int64(s)))
    diag = h * math.sqrt(2.0)
    while heap:
        gu, u = heapq.heappop(heap)
        if closed[u] or gu > g[u]:
            continue
        closed[u] = True
        ui, uj = u % n, u // n
        p = parent[u]
        for dj in range(-1, 2):
            for di in range(-1, 2):
                if di == 0 and dj == 0:
                    continue
                vi, vj = ui + di, uj + dj
                if vi < 0 or vj < 0 or vi >= n or vj >= n:
                    continue
                v = vj * n + vi
                if closed[v] or not free[v]:
                    continue
                if di != 0 and dj != 0 and not (free[uj * n + vi] and free[vj * n + ui]):
                    continue  # no cutting a blocked corner
                vx, vy = (vi + 0.5) * h, (vj + 0.5) * h
                cand, via = gu + (diag if di != 0 and dj != 0 else h), u
                # The parent's line of sight is tested only when it could improve g[v].
                if p == ROOT_GOAL:
                    alt = math.hypot(vx - gx, vy - gy)
                    if alt < g[v] and clear_line(
                        vx, vy, gx, gy, verts, piece_start, boxes, circles, c, index
                    ):
                        cand, via = alt, ROOT_GOAL
                elif p >= 0:
                    px, py = (p % n + 0.5) * h, (p // n + 0.5) * h
                    alt = g[p] + math.hypot(vx - px, vy - py)
                    if (
                        alt <= cand
                        and alt < g[v]
                        and clear_line(vx, vy, px, py, verts, piece_start, boxes, circles, c, index)
                    ):
                        cand, via = alt, p
                if cand < g[v]:
                    g[v] = cand
                    parent[v] = via
                    heapq.heappush(heap, (cand, np.int64(v)))


@jit()
def _components(free: np.ndarray, todo: np.ndarray, n: int) -> np.ndarray:
    """Label the connected parts (8 neighbours, no corner cutting) of the cells ``todo``."""
    label = np.full(n * n, -1, dtype=np.int64)
    stack = np.zeros(n * n, dtype=np.int64)
    count = 0
    for start in range(n * n):
        if not todo[start] or label[start] >= 0:
            continue
        label[start] = count
        top = 1
        stack[0] = start
        while top > 0:
            top -= 1
            u = stack[top]
            ui, uj = u % n, u // n
            for dj in range(-1, 2):
                for di in range(-1, 2):
                    vi, vj = ui + di, uj + dj
                    if vi < 0 or vj < 0 or vi >= n or vj >= n:
                        continue
                    v = vj * n + vi
                    if not todo[v] or label[v] >= 0:
                        continue
                    if di != 0 and dj != 0 and not (free[uj * n + vi] and free[vj * n + ui]):
                        continue
                    label[v] = count
                    stack[top] = v
                    top += 1
        count += 1
    return label


@jit()
def _spread(source: np.ndarray, d: np.ndarray, passable: np.ndarray, n: int, h: float) -> None:
    """Multi-source Dijkstra into the cells without a ``source`` yet, through ``passable``
    cells only: each takes the source (nearest cell that has one) of its neighbour."""
    heap = [(0.0, np.int64(0))]
    heap.pop()
    for u in range(n * n):
        if source[u] >= 0:
            heapq.heappush(heap, (d[u], np.int64(u)))
    diag = h * math.sqrt(2.0)
    while heap:
        du, u = heapq.heappop(heap)
        if du > d[u]:
            continue
        ui, uj = u % n, u // n
        for dj in range(-1, 2):
            for di in range(-1, 2):
                vi, vj = ui + di, uj + dj
                if (di == 0 and dj == 0) or vi < 0 or vj < 0 or vi >= n or vj >= n:
                    continue
                v = vj * n + vi
                if not passable[v]:
                    continue
                alt = du + (diag if di != 0 and dj != 0 else h)
                if alt < d[v]:
                    d[v] = alt
                    source[v] = source[u]
                    heapq.heappush(heap, (alt, np.int64(v)))


@jit()
def _waypoints(
    free: np.ndarray,
    parent: np.ndarray,
    n: int,
    h: float,
    gx: float,
    gy: float,
    verts: np.ndarray,
    piece_start: np.ndarray,
    boxes: np.ndarray,
    circles: np.ndarray,
    c: float,
    index: tuple[int, float, np.ndarray, np.ndarray],
) -> np.ndarray:
    """Each free cell's waypoint: the farthest point along its path (parent pointers,
    ending at the goal) still in clear line of sight of its centre."""
    cells = n * n
    waypoint = np.zeros((cells, 2))
    for u in range(cells):
        x, y = (u % n + 0.5) * h, (u // n + 0.5) * h
        if not free[u]:
            continue
        lx, ly = x, y  # last visible point of the path
        v = parent[u]
        first = True
        while True:
            if v >= 0:
                vx, vy = (v % n + 0.5) * h, (v // n + 0.5) * h
            else:
                vx, vy = gx, gy
            # The parent was seen by the planner (or is a neighbouring cell).
            seen = first and v != ROOT_SELF
            first = False
            if seen or clear_line(x, y, vx, vy, verts, piece_start, boxes, circles, c, index):
                lx, ly = vx, vy
                if v < 0:
                    break
                v = parent[v]
                if v == ROOT_SELF:
                    v = ROOT_GOAL  # a partial route ends towards the goal
                continue
            lo, hi = 0.0, 1.0
            for _ in range(BISECTIONS):
                mid = 0.5 * (lo + hi)
                mx, my = lx + mid * (vx - lx), ly + mid * (vy - ly)
                if clear_line(x, y, mx, my, verts, piece_start, boxes, circles, c, index):
                    lo = mid
                else:
                    hi = mid
            lx, ly = lx + lo * (vx - lx), ly + lo * (vy - ly)
            break
        if lx == x and ly == y:  # nothing visible (a partial route's end): towards the goal
            lx, ly = gx, gy
        waypoint[u, 0], waypoint[u, 1] = lx, ly
    return waypoint


@jit()
def plan_route(
    verts: np.ndarray,
    piece_start: np.ndarray,
    boxes: np.ndarray,
    circles: np.ndarray,
    n: int,
    h: float,
    gx: float,
    gy: float,
    goal_radius: float,
    c: float,
    index: tuple[int, float, np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Waypoint (n n, 2), geodesic distance, reachability and freedom of every cell
    (``boxes``: the pieces' bounding boxes, and ``index`` the obstacle index, as the
    geometry carries them)."""
    cells = n * n
    free = np.zeros(cells, dtype=np.bool_)
    solid = np.zeros(cells, dtype=np.bool_)
    for u in range(cells):
        x, y = (u % n + 0.5) * h, (u // n + 0.5) * h
        free[u] = clear_line(x, y, x, y, verts, piece_start, boxes, circles, c, index)
        solid[u] = not clear_line(x, y, x, y, verts, piece_start, boxes, circles, 0.0, index)
    g = np.full(cells, np.inf)
    parent = np.full(cells, NO_PARENT, dtype=np.int64)
    seeds = []
    for u in range(cells):
        x, y = (u % n + 0.5) * h, (u // n + 0.5) * h
        if free[u] and math.hypot(x - gx, y - gy) <= goal_radius:
            g[u] = math.hypot(x - gx, y - gy)
            parent[u] = ROOT_GOAL
            seeds.append(u)
    if seeds:
        _theta_star(
            np.array(seeds),
            free,
            n,
            h,
            gx,
            gy,
            verts,
            piece_start,
            boxes,
            circles,
            c,
            g,
            parent,
            index,
        )
    reach = free & (parent != NO_PARENT)
    # Cut-off parts: a partial route to each part's cell nearest the goal.
    cut = free & ~reach
    if cut.any():
        label = _components(free, cut, n)
        parts = label.max() + 1
        best = np.full(parts, -1, dtype=np.int64)
        best_d = np.full(parts, np.inf)
        for u in range(cells):
            if label[u] >= 0:
                x, y = (u % n + 0.5) * h, (u // n + 0.5) * h
                d = math.hypot(x - gx, y - gy)
                if d < best_d[label[u]]:
                    best_d[label[u]], best[label[u]] = d, u
        for q in range(parts):
            g[best[q]] = best_d[q]
            parent[best[q]] = ROOT_SELF
        _theta_star(
            best, free, n, h, gx, gy, verts, piece_start, boxes, circles, c, g, parent, index
        )
    waypoint = _waypoints(free, parent, n, h, gx, gy, verts, piece_start, boxes, circles, c, index)
    # Cells inside the inflated zone: the waypoint of the nearest free cell, reached
    # without crossing a solid obstacle where possible.
    source = np.full(cells, -1, dtype=np.int64)
    d = np.full(cells, np.inf)
    for u in range(cells):
        if free[u]:
            source[u], d[u] = u, 0.0
    if free.any():
        _spread(source, d, ~solid, n, h)
        _spread(source, d, np.ones(cells, dtype=np.bool_), n, h)
    dist = np.empty(cells)
    for u in range(cells):
        s = source[u]
        if s < 0:  # nothing free at all: straight at the goal
            x, y = (u % n + 0.5) * h, (u // n + 0.5) * h
            waypoint[u, 0], waypoint[u, 1] = gx, gy
            dist[u] = math.hypot(x - gx, y - gy)
            continue
        if s != u:
            waypoint[u, 0], waypoint[u, 1] = waypoint[s, 0], waypoint[s, 1]
            reach[u] = reach[s]
        dist[u] = g[s] + d[u]
    return waypoint, dist, reach, free


@jit()
def route_cell(route: RouteField, x: float, y: float) -> int:
    """Index of the route cell holding (x, y) (clamped to the grid)."""
    n = route.cells
    i = min(n - 1, max(0, int(x / route.cell)))
    j = min(n - 1, max(0, int(y / route.cell)))
    return j * n + i


@jit()
def route_waypoint(
    route: RouteField, geo: ObstacleGeometry, x: float, y: float, gx: float, gy: float
) -> tuple[float, float]:
    """Where a flock at (x, y) heads for: the goal itself when the straight segment keeps
    the route's clearance from every obstacle (or there is no route), else its cell's
    waypoint."""
    if route.cells == 0 or segment_clear(x, y, gx, gy, geo, route.clearance):
        return gx, gy
    u = route_cell(route, x, y)
    return route.waypoint[u, 0], route.waypoint[u, 1]


@jit()
def flock_waypoints(
    points: np.ndarray,
    active: np.ndarray,
    route: RouteField,
    geo: ObstacleGeometry,
    gx: float,
    gy: float,
    out: np.ndarray,
) -> None:
    """:func:`route_waypoint` of every (K, M, 2) point of the running episodes into ``out``
    (the goal for the others)."""
    for k in range(points.shape[0]):
        for j in range(points.shape[1]):
            if active[k]:
                wx, wy = route_waypoint(route, geo, points[k, j, 0], points[k, j, 1], gx, gy)
            else:
                wx, wy = gx, gy
            out[k, j, 0], out[k, j, 1] = wx, wy


@jit()
def route_distance(
    x: float,
    y: float,
    gx: float,
    gy: float,
    geo: ObstacleGeometry,
    cells: int,
    cell: float,
    clearance: float,
    dist: np.ndarray,
) -> float:
    """Route length from (x, y) to the goal: the straight distance when the segment keeps
    the route's clearance from every obstacle (or there is no route) -- the very same
    float -- else the geodesic ``dist`` interpolated bilinearly between the four nearest
    cell centres, never less than the straight distance.  (The route's fields spread
    out, as perception takes them.)"""
    straight = math.hypot(x - gx, y - gy)
    if cells == 0 or segment_clear(x, y, gx, gy, geo, clearance):
        return straight
    fx = min(cells - 1.0, max(0.0, x / cell - 0.5))
    fy = min(cells - 1.0, max(0.0, y / cell - 0.5))
    i0, j0 = min(cells - 2, int(fx)), min(cells - 2, int(fy))
    ax, ay = fx - i0, fy - j0
    u = j0 * cells + i0
    d = (
        (1.0 - ax) * (1.0 - ay) * dist[u]
        + ax * (1.0 - ay) * dist[u + 1]
        + (1.0 - ax) * ay * dist[u + cells]
        + ax * ay * dist[u + cells + 1]
    )
    return max(straight, d)
