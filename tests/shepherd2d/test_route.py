"""The flock's route around obstacles (shepherd2d.route) and the route-aware dog."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from shapely.geometry import LineString, MultiPoint, Point
from shapely.ops import substring

from policies import StrombomPolicy
from shepherd2d.geometry import empty_geometry, segment_clear
from shepherd2d.kernel_params import P_DRIVE_OFF
from shepherd2d.observation import COLLECT, DRIVE
from shepherd2d.obstacles import CircleObstacle, PolygonObstacle
from shepherd2d.planner import planner_geometry
from shepherd2d.route import ROUTE_CELLS, build_route, plan_route, route_cell
from shepherd2d.runner import run_world
from shepherd2d.scenario import debie2021, load_scenario
from shepherd2d.terrain import Terrain
from shepherd2d.world import World


def with_model(scenario, **changes):
    return scenario.replace(model=dataclasses.replace(scenario.model, **changes))


def centres(n: int, h: float) -> np.ndarray:
    u = np.arange(n * n)
    return np.stack([(u % n + 0.5) * h, (u // n + 0.5) * h], axis=1)


def test_open_paddock_geodesic_is_the_straight_line_and_every_waypoint_the_goal():
    g = empty_geometry()
    n, h = ROUTE_CELLS, 5.0
    waypoint, dist, reach, free = plan_route(
        g.verts,
        g.piece_start,
        g.piece_box,
        g.circles,
        n,
        h,
        0.0,
        0.0,
        30.0,
        14.7,
        (g.index_cells, g.index_cell, g.index_start, g.index_items),
    )
    straight = np.hypot(*centres(n, h).T)
    assert free.all() and reach.all()
    assert np.abs(dist - straight).max() <= h * math.sqrt(2.0)
    assert (waypoint == 0.0).all()


def _detour(p: tuple[float, float], c: float) -> float:
    """Exact shortest path from p to the goal (0, 0) round the right end of wall_gap's
    left wall inflated by c: the right-hand chain of the convex hull of p, goal and the
    inflated wall end (the left end touches the paddock wall)."""
    end = LineString([(220, 100), (220, 110)]).buffer(c, quad_segs=256)
    ring = MultiPoint([p, (0, 0)]).union(end).convex_hull.exterior
    a, b = sorted((ring.project(Point(p)), ring.project(Point(0, 0))))
    chain = substring(ring, a, b)
    right = chain.distance(Point(220 + c, 105)) < 1e-6
    return chain.length if right else ring.length - chain.length


@pytest.fixture(scope="module")
def wall_gap_route():
    return World(load_scenario("wall_gap"), [0]).route


@pytest.mark.parametrize("p", [(102.5, 302.5), (252.5, 252.5), (402.5, 402.5), (22.5, 252.5)])
def test_wall_with_a_gap_routes_the_flock_through_the_gap(wall_gap_route, p):
    route = wall_gap_route
    c = route.clearance
    u = route_cell(route, *p)
    assert route.free[u] and route.reach[u]
    wx, wy = route.waypoint[u]
    # the waypoint lies in the gap (between the walls' ends, x in [220, 280]), at the wall
    assert 220.0 < wx < 280.0
    assert 80.0 <= wy <= 130.0
    exact = _detour(p, c)
    assert exact - 1e-6 <= route.dist[u] <= 1.03 * exact


def test_below_the_wall_the_waypoint_is_the_goal(wall_gap_route):
    for p in [(52.5, 52.5), (402.5, 52.5), (202.5, 82.5)]:
        u = route_cell(wall_gap_route, *p)
        assert tuple(wall_gap_route.waypoint[u]) == (0.0, 0.0)
        assert abs(wall_gap_route.dist[u] - math.hypot(*p)) < 1e-9


def test_a_gap_narrower_than_the_clearance_is_closed_to_the_route():
    narrow = [
        PolygonObstacle(points=((0.0, 100.0), (245.0, 100.0), (245.0, 110.0), (0.0, 110.0))),
        PolygonObstacle(points=((255.0, 100.0), (500.0, 100.0), (500.0, 110.0), (255.0, 110.0))),
    ]
    sc = debie2021()  # a body fits through 10 m; a scenario file would be refused
    route = build_route(planner_geometry(narrow, sc), sc)
    u = route_cell(route, 250.0, 300.0)
    assert route.free[u] and not route.reach[u]


def test_a_cut_off_goal_gives_a_partial_route_without_error():
    sc = debie2021()
    wall = PolygonObstacle(points=((0.0, 200.0), (500.0, 200.0), (500.0, 210.0), (0.0, 210.0)))
    route = build_route(planner_geometry([wall], sc), sc)  # a file would be refused
    y = centres(route.cells, route.cell)[:, 1]
    assert not route.reach[y > 210.0].any() and route.reach[(y < 200.0) & route.free].all()
    assert np.isfinite(route.dist).all() and np.isfinite(route.waypoint).all()
    # the partial route leads to the cut-off part's cell nearest the goal
    u = route_cell(route, 402.5, 402.5)
    assert route.waypoint[u, 0] < 30.0 and 200.0 < route.waypoint[u, 1] < 240.0
    assert route.dist[u] > math.hypot(402.5, 402.5)
    # and a world with that route runs
    world = World(sc, [0])
    world._geometry, world._route = planner_geometry([wall], sc), route
    world._terrain = Terrain(world._geometry, world._route)
    world.set_state(0, sheep=np.full((20, 2), 400.0) + np.arange(20)[:, None])
    for _ in range(5):
        world.step(np.full((1, 1), DRIVE))
    assert np.isfinite(world.target).all()


def test_a_cell_inside_the_inflated_zone_takes_a_free_neighbours_waypoint(wall_gap_route):
    route = wall_gap_route
    for p in [(152.5, 117.5), (352.5, 117.5)]:  # just above the wall, inside c
        u = route_cell(route, *p)
        assert not route.free[u] and route.reach[u]
        wx, wy = route.waypoint[u]
        assert 220.0 < wx < 280.0 and 80.0 <= wy <= 130.0
        # it is the waypoint of a free cell on the same side of the wall
        donors = np.flatnonzero(route.free & (route.waypoint == route.waypoint[u]).all(axis=1))
        assert (centres(route.cells, route.cell)[donors, 1] > 110.0).any()
    u = route_cell(route, 152.5, 92.5)  # just below the wall: straight to the goal
    assert not route.free[u] and tuple(route.waypoint[u]) == (0.0, 0.0)


def test_adding_and_removing_an_obstacle_rebuilds_the_route():
    world = World(debie2021(), [0])
    assert world.route.cells == 0
    rock = CircleObstacle(center=(150.0, 150.0), radius=12.0)
    world.add_obstacle(rock)
    route = world.route
    assert route.cells == ROUTE_CELLS and not route.free[route_cell(route, 150.0, 150.0)]
    u = route_cell(route, 302.5, 302.5)  # behind the rock, on the diagonal
    assert tuple(route.waypoint[u]) != (0.0, 0.0)
    world.remove_obstacle(rock)
    assert world.route.cells == 0


def _drive_target(world: World) -> np.ndarray:
    world.step(np.full((1, 1), DRIVE))
    return world.target[0, 0].copy()


def test_route_false_restores_the_straight_line_drive():
    flock = np.array([[100.0 + i % 5, 300.0 + i // 5] for i in range(20)])
    sc = load_scenario("wall_gap")
    targets = {}
    for on in (True, False):
        world = World(with_model(sc, route=on), [0])
        assert (world.route.cells > 0) == on
        world.set_state(0, sheep=flock, dogs=np.array([[300.0, 450.0]]))
        targets[on] = _drive_target(world)
        g = world._gcm[0, 0]
        off = world.params[P_DRIVE_OFF]
        away = world.route.waypoint[route_cell(world.route, *g)] if on else np.zeros(2)
        expected = g + off * (g - away) / np.linalg.norm(g - away)
        assert np.allclose(targets[on], expected)
    assert not np.allclose(targets[True], targets[False])


def test_collecting_behind_a_wall_pushes_the_straggler_along_its_route():
    sc = load_scenario("wall_gap")
    flock = np.array([[250.0 + i % 4, 60.0 + i // 4] for i in range(19)] + [[100.0, 300.0]])
    world = World(sc, [0])
    world.set_state(0, sheep=flock, dogs=np.array([[50.0, 450.0]]))
    world.step(np.full((1, 1), COLLECT))  # the furthest sheep: the one above the wall
    f = world._perceived[0, 0, 19]
    wp = world.route.waypoint[route_cell(world.route, *f)]
    expected = f + world.params[11] * (f - wp) / np.linalg.norm(f - wp)  # P_COLLECT_OFF
    assert np.allclose(world.target[0, 0], expected)


def _run_positions(scenario, seed):
    world = World(scenario, [seed, seed + 1])
    positions = []
    run_world(world, StrombomPolicy(), on_step=lambda w: positions.append(w.pos.copy()))
    return world, np.asarray(positions)


@pytest.mark.parametrize("noise", [0.0, 0.5])
@pytest.mark.parametrize("far_rock", [False, True])
def test_open_ground_is_bit_identical_with_and_without_the_route(noise, far_rock):
    base = debie2021().replace(max_steps=400, actuation_noise=noise, perception_noise=noise / 5)
    if far_rock:  # a route is built, but no line to the goal ever comes near the rock
        base = base.replace(obstacles=(CircleObstacle(center=(485.0, 485.0), radius=5.0),))
    for seed in (3, 11):
        on, pos_on = _run_positions(base, seed)
        off, pos_off = _run_positions(with_model(base, route=False), seed)
        assert (on.route.cells > 0) == far_rock and off.route.cells == 0
        assert pos_on.shape == pos_off.shape and np.array_equal(pos_on, pos_off)
        assert on.metrics() == off.metrics()


def test_segment_test_of_the_waypoint_and_the_drive_agree(wall_gap_route):
    """Where the line to the goal is clear with the route's clearance the flock heads
    for the goal itself; where it is not, the waypoint is in clear sight of the cell."""
    route = wall_gap_route
    geo = planner_geometry(load_scenario("wall_gap").obstacles, load_scenario("wall_gap"))
    pts = centres(route.cells, route.cell)
    for u in range(0, route.cells**2, 97):
        if not route.free[u]:
            continue
        x, y = pts[u]
        wx, wy = route.waypoint[u]
        assert (
            segment_clear(x, y, wx, wy, geo, route.clearance) or math.hypot(wx - x, wy - y) < 1e-9
        )
