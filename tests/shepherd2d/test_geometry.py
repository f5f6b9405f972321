"""The compiled geometry's shortcuts: the clearance grid and the bounding-box culling of
segment tests must never change an answer, only skip work."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from shepherd2d.geometry import (
    CLEAR_CELLS,
    admitted,
    far_from_obstacles,
    intrudes,
    keep_out,
    push_out,
    segment_clear,
)
from shepherd2d.obstacles import CircleObstacle, PolygonObstacle
from shepherd2d.planner import planner_geometry
from shepherd2d.scenario import debie2021, load_scenario

MAPS = ("wall_gap", "l_wall", "corridor", "u_trap", "broken_t", "rocks", "dropped_wall")


def _shapes(obstacles) -> list:
    out = []
    for o in obstacles:
        if isinstance(o, CircleObstacle):
            out.append(shapely.Point(o.center).buffer(o.radius, quad_segs=256))
        else:
            out.append(shapely.Polygon(o.points))
    return out


def _without_shortcuts(geo):
    """The same geometry with a grid that never vouches for a point and boxes that
    cover the whole plane: every test runs in full."""

    def huge(boxes):
        return np.tile([-1e9, -1e9, 1e9, 1e9], (len(boxes), 1)).astype(float)

    return geo._replace(
        clear=np.zeros_like(geo.clear),
        piece_box=huge(geo.piece_box),
        outline_box=huge(geo.outline_box),
    )


@pytest.mark.parametrize("name", MAPS)
def test_grid_bound_never_exceeds_the_true_distance(name):
    """Every bound in the grid is at most the distance of any point of its cell to the
    nearest obstacle (checked against shapely at random points, and 0 inside one)."""
    scenario = load_scenario(name)
    geo = planner_geometry(scenario.obstacles, scenario)
    solids = shapely.union_all(_shapes(scenario.obstacles))
    rng = np.random.default_rng(1)
    pts = rng.uniform(0.0, scenario.paddock_size, (3000, 2))
    h = geo.clear_cell
    assert geo.clear.shape == (CLEAR_CELLS, CLEAR_CELLS)
    assert h == pytest.approx(scenario.paddock_size / CLEAR_CELLS)
    for x, y in pts:
        bound = geo.clear[int(y / h), int(x / h)]
        p = shapely.Point(x, y)
        if solids.contains(p):
            assert bound == 0.0
        else:
            # the circles are polygons with 1024 sides here: allow their chord error
            assert bound <= solids.boundary.distance(p) + 1e-3
    # and the grid is not vacuous: most of an open paddock is vouched for at 1 m
    assert np.mean(geo.clear > 1.0) > 0.5


@pytest.mark.parametrize("name", MAPS)
def test_shortcuts_give_the_same_answers_as_the_full_tests(name):
    """push_out, keep_out and segment_clear return the very same floats and flags with and
    without the grid and the boxes, at random points, near the obstacles too."""
    scenario = load_scenario(name)
    geo = planner_geometry(scenario.obstacles, scenario)
    full = _without_shortcuts(geo)
    size = scenario.paddock_size
    rng = np.random.default_rng(7)
    pts = rng.uniform(-20.0, size + 20.0, (1500, 2))
    # half of them within 8 m of a vertex, where the full test matters
    verts = np.concatenate([geo.outline_verts, geo.circles[:, :2]])
    near = verts[rng.integers(0, len(verts), 1500)] + rng.normal(0.0, 8.0, (1500, 2))
    pts = np.concatenate([pts, near])
    skipped = 0
    for (x, y), (u, v) in zip(pts, pts[::-1], strict=True):
        for c in (0.0, 0.5, 3.0, 25.0):
            pushed = push_out(x, y, geo, c)
            assert pushed == push_out(x, y, full, c)
            assert intrudes(x, y, geo, c) == intrudes(x, y, full, c) == (pushed != (x, y))
            assert segment_clear(x, y, u, v, geo, c) == segment_clear(x, y, u, v, full, c)
            skipped += far_from_obstacles(geo.clear, geo.clear_cell, x, y, c)
        for r in (1.0, 2.5):
            assert keep_out(x, y, r, size, geo) == keep_out(x, y, r, size, full)
            s_clear, s_cell = geo.clear, geo.clear_cell
            kept = keep_out(x, y, r, size, full)
            if admitted(s_clear, s_cell, x, y, r, size):
                assert kept == (x, y)
    assert skipped > len(pts)  # the shortcut is taken, not just harmless


def test_a_point_just_outside_a_circle_is_not_vouched_for():
    """A hand-computed case: cell side 500/128 m; a point 0.1 m off a rock of radius 10
    lies within the cell's half-diagonal of the surface, so the grid must not vouch."""
    rock = CircleObstacle(center=(250.0, 250.0), radius=10.0)
    scenario = debie2021().replace(obstacles=(rock,))
    geo = planner_geometry([rock], scenario)
    x, y = 260.1, 250.0
    assert not far_from_obstacles(geo.clear, geo.clear_cell, x, y, 0.0)
    # 40 m away the bound is at least 40 - 10 - half a diagonal (2.77 m) - one cell
    h = 500.0 / CLEAR_CELLS
    bound = geo.clear[int(250.0 / h), int(300.0 / h)]
    assert bound >= 40.0 - h * math.sqrt(0.5) - h - 1e-6
    assert far_from_obstacles(geo.clear, geo.clear_cell, 300.0, 250.0, 30.0)
    assert not far_from_obstacles(geo.clear, geo.clear_cell, 300.0, 250.0, 40.0)


def test_points_off_the_grid_are_never_vouched_for():
    wall = PolygonObstacle(points=((100.0, 100.0), (400.0, 100.0), (400.0, 110.0), (100.0, 110.0)))
    scenario = debie2021().replace(obstacles=(wall,))
    geo = planner_geometry([wall], scenario)
    for x, y in ((-1.0, 250.0), (250.0, -0.5), (500.0, 10.0), (600.0, 600.0), (math.nan, 3.0)):
        assert not far_from_obstacles(geo.clear, geo.clear_cell, x, y, 0.0)


def _shortest(geo, s, t, clearance, *, from_node: int | None = None):
    """Reference: plain Dijkstra from s (or from way-point ``from_node``) over the
    way-points to t, every edge tested with the planner's clearances (s sees with 0; the
    way-points see each other and t with the dog's clearance)."""
    import heapq

    pts = [tuple(s), *(tuple(p) for p in geo.nodes), tuple(t)]
    last = len(pts) - 1

    def sees(a, b):
        if a == 0:
            return segment_clear(*pts[a], *pts[b], geo, 0.0)
        if b == last:
            return segment_clear(*pts[a], *pts[b], geo, clearance)
        return bool(geo.vis[a - 1, b - 1])

    start = 0 if from_node is None else from_node + 1
    dist = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, a = heapq.heappop(heap)
        if a == last:
            return d
        if d > dist.get(a, math.inf):
            continue
        for b in range(1, last + 1):
            if b != a and sees(a, b):
                nd = d + math.dist(pts[a], pts[b])
                if nd < dist.get(b, math.inf):
                    dist[b] = nd
                    heapq.heappush(heap, (nd, b))
    return math.inf


@pytest.mark.parametrize("name", ("rocks", "broken_t", "u_trap"))
def test_the_dog_heads_for_the_first_way_point_of_a_shortest_path(name):
    """next_waypoint's pruned search returns the first corner of a shortest path (checked
    against a plain Dijkstra that tests every edge), or t itself when t is in sight."""
    from shepherd2d.planner import next_waypoint

    scenario = load_scenario(name)
    geo = planner_geometry(scenario.obstacles, scenario)
    rng = np.random.default_rng(3)
    clearance = scenario.model.dog_radius
    checked = 0
    for _ in range(1500):
        s, t = rng.uniform(5.0, scenario.paddock_size - 5.0, (2, 2))
        if push_out(*s, geo, 0.0) != tuple(s) or push_out(*t, geo, clearance) != tuple(t):
            continue  # inside an obstacle: the dog never plans from or to there
        w = next_waypoint(*s, *t, geo, clearance)
        if segment_clear(*s, *t, geo, 0.0):
            assert w == tuple(t)
            continue
        best = _shortest(geo, s, t, clearance)
        if math.isinf(best):
            assert w == tuple(t)
            continue
        node = int(np.flatnonzero((geo.nodes == w).all(axis=1))[0])
        rest = _shortest(geo, s, t, clearance, from_node=node)
        assert math.dist(s, w) + rest == pytest.approx(best, rel=1e-9, abs=1e-9)
        checked += 1
    assert checked > 50
