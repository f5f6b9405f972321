"""Many obstacles: a world builds in about O(P log P), the shortcuts that make it so
never change an answer, and past ``MAX_OBSTACLES`` a scenario, a file or a drop is
refused in one line."""

from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np
import pytest
import shapely
from support import ROOT

from shepherd2d.cli.bench.build import random_rocks
from shepherd2d.geometry import CLEAR_CELLS, intrudes, segment_clear
from shepherd2d.obstacles import CircleObstacle, PolygonObstacle
from shepherd2d.planner import DENSE_NODES, next_waypoint, planner_geometry, visibility
from shepherd2d.route import build_route, clear_line
from shepherd2d.scenario import ScenarioError, debie2021, load_scenario
from shepherd2d.scenario.validation import MAX_OBSTACLES
from shepherd2d.world import World

MAPS = ("wall_gap", "l_wall", "corridor", "u_trap", "broken_t", "rocks", "dropped_wall")


@pytest.fixture(scope="module")
def crowded():
    """300 rocks and 40 boxes, some overlapping: an index, a windowed grid, a sparse graph."""
    rocks = random_rocks(300, seed=4)
    rng = np.random.default_rng(5)
    boxes = []
    for _ in range(40):
        x, y = rng.uniform(60.0, 440.0, 2)
        w, h = rng.uniform(5.0, 40.0, 2)
        boxes.append(PolygonObstacle(points=((x, y), (x + w, y), (x + w, y + h), (x, y + h))))
    # an L-shape too, whose convex pieces share an inner edge
    boxes.append(
        PolygonObstacle(
            points=((300, 300), (360, 300), (360, 308), (308, 308), (308, 360), (300, 360))
        )
    )
    scenario = rocks.replace(obstacles=rocks.obstacles + tuple(boxes))
    return scenario, planner_geometry(scenario.obstacles, scenario)


def test_a_crowded_paddock_gets_an_index_a_sparse_graph_and_a_windowed_grid(crowded):
    _, geo = crowded
    assert geo.index_cells > 1 and len(geo.index_items) >= len(geo.circles)
    assert len(geo.nodes) > DENSE_NODES
    assert geo.vis.shape == (0, 0)  # no G x G matrix
    degree = np.diff(geo.adj_start)
    assert len(geo.adj) == degree.sum() and degree.mean() < 40  # sparse: O(G) edges
    # symmetric, sorted neighbour lists
    for u in range(0, len(geo.nodes), 97):
        nbrs = geo.adj[geo.adj_start[u] : geo.adj_start[u + 1]]
        assert np.all(np.diff(nbrs) > 0)
        for v in nbrs:
            assert u in geo.adj[geo.adj_start[v] : geo.adj_start[v + 1]]


@pytest.mark.parametrize("name", MAPS)
def test_the_shipped_maps_keep_their_complete_graph_and_no_index(name):
    sc = load_scenario(name)
    geo = planner_geometry(sc.obstacles, sc)
    assert geo.index_cells == 0
    assert geo.vis.shape == (len(geo.nodes), len(geo.nodes))
    assert np.array_equal(geo.vis, visibility(geo.nodes, geo, sc.model.dog_radius))


def _random_segments(rng: np.random.Generator, count: int) -> np.ndarray:
    a = rng.uniform(-20.0, 520.0, (count, 2))
    length = rng.choice([0.0, 3.0, 30.0, 300.0], count)
    angle = rng.uniform(0.0, 2.0 * math.pi, count)
    b = a + length[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return np.hstack([a, b])


def test_the_indexed_segment_tests_give_the_answers_of_the_full_loops(crowded):
    """segment_clear and the route's clear_line, with and without the index, at random
    segments of every length (points and segments beyond the paddock too), clearances 0
    to 15 m: the same flags."""
    _, geo = crowded
    linear = geo._replace(index_cells=0)
    rng = np.random.default_rng(0)
    segments = _random_segments(rng, 4000)
    for clearance in (0.0, 0.75, 15.0):
        blocked = 0
        for ax, ay, bx, by in segments:
            indexed = segment_clear(ax, ay, bx, by, geo, clearance)
            assert indexed == segment_clear(ax, ay, bx, by, linear, clearance)
            blocked += not indexed
            if clearance > 0:
                arrays = (geo.verts, geo.piece_start, geo.piece_box, geo.circles, clearance)
                index = (geo.index_cells, geo.index_cell, geo.index_start, geo.index_items)
                none = (0, geo.index_cell, geo.index_start, geo.index_items)
                assert clear_line(ax, ay, bx, by, *arrays, index) == clear_line(
                    ax, ay, bx, by, *arrays, none
                )
        assert 0.1 < blocked / len(segments) < 0.95  # the test is not vacuous


@pytest.mark.slow
def test_the_windowed_clearance_grid_stays_a_lower_bound(crowded):
    scenario, geo = crowded
    solids = shapely.union_all(
        [
            shapely.Point(o.center).buffer(o.radius, quad_segs=256)
            if isinstance(o, CircleObstacle)
            else shapely.Polygon(o.points)
            for o in scenario.obstacles
        ]
    )
    rng = np.random.default_rng(2)
    h = geo.clear_cell
    for x, y in rng.uniform(0.0, scenario.paddock_size, (3000, 2)):
        bound = geo.clear[int(y / h), int(x / h)]
        p = shapely.Point(x, y)
        assert bound == 0.0 if solids.contains(p) else bound <= solids.boundary.distance(p) + 1e-3
    assert geo.clear.shape == (CLEAR_CELLS, CLEAR_CELLS) and np.mean(geo.clear > 1.0) > 0.3


@pytest.mark.slow
def test_the_sparse_planner_heads_along_a_path_not_much_longer_than_the_shortest(crowded):
    """From random starts to random targets: the sparse graph's first way-point is seen
    from s, and the path through it is within 25% of the shortest path over the complete
    graph (the same way-points, every pair tested)."""
    import heapq

    scenario, geo = crowded
    clearance = scenario.model.dog_radius
    rng = np.random.default_rng(7)
    nodes = geo.nodes
    complete = visibility(nodes, geo, clearance)

    def shortest(s: np.ndarray, t: np.ndarray) -> float:
        dist = {-1: 0.0}
        heap = [(0.0, -1)]
        while heap:
            d, a = heapq.heappop(heap)
            if d > dist.get(a, math.inf):
                continue
            pa = s if a < 0 else nodes[a]
            if segment_clear(*pa, *t, geo, 0.0 if a < 0 else clearance):
                return d + math.dist(pa, t)
            seen = (
                [v for v in range(len(nodes)) if segment_clear(*s, *nodes[v], geo, 0.0)]
                if a < 0
                else np.flatnonzero(complete[a])
            )
            for v in seen:
                nd = d + math.dist(pa, nodes[v])
                if nd < dist.get(v, math.inf):
                    dist[v] = nd
                    heapq.heappush(heap, (nd, v))
        return math.inf

    checked = 0
    for _ in range(30):
        s, t = rng.uniform(40.0, 460.0, (2, 2))
        if intrudes(*s, geo, 0.0) or intrudes(*t, geo, clearance):
            continue  # the dog never plans from inside an obstacle, nor to one
        w = np.array(next_waypoint(*s, *t, geo, clearance))
        best = shortest(s, t)
        if np.array_equal(w, t):
            assert segment_clear(*s, *t, geo, 0.0) or math.isinf(best) or best > 0
            continue
        assert segment_clear(*s, *w, geo, 0.0)
        via = math.dist(s, w) + shortest(w, t)
        assert via <= 1.25 * best + 1e-6
        checked += 1
    assert checked > 10


@pytest.mark.slow  # 1.0-1.8 s: make test-fast stays under 2 minutes (CI runs every test)
def test_a_world_of_many_rocks_runs_and_its_drops_replan():
    field = random_rocks(600, seed=3)
    world = World(field.replace(max_steps=20), [0, 1])
    drop = CircleObstacle(center=tuple(world.sheep[0].mean(axis=0)), radius=8.0)
    world.add_obstacle(drop)
    for _ in range(5):
        world.step(np.zeros((2, 1), dtype=np.int64))
    assert np.all(np.isfinite(world.pos))
    assert build_route(world._geometry, world.scenario).cells > 0


def _many(count: int) -> tuple[CircleObstacle, ...]:
    return tuple(
        CircleObstacle(center=(100.0 + (i % 60) * 6.0, 100.0 + (i // 60) * 6.0), radius=2.0)
        for i in range(count)
    )


def test_a_scenario_with_more_than_max_obstacles_is_refused_in_one_line():
    with pytest.raises(ScenarioError) as info:
        debie2021().replace(obstacles=_many(MAX_OBSTACLES + 1))
    assert str(info.value) == (
        f"<arguments>: obstacles: {MAX_OBSTACLES + 1} obstacles, the most allowed is "
        f"{MAX_OBSTACLES}"
    )


@pytest.mark.slow
def test_a_file_with_too_many_obstacles_is_refused_before_they_are_read(tmp_path):
    path = tmp_path / "crowd.toml"
    rock = '[[obstacles]]\nkind = "circle"\ncenter = [250.0, 250.0]\nradius = 2.0\n'
    path.write_text(rock * (MAX_OBSTACLES + 1))
    start = time.perf_counter()
    run = subprocess.run(
        [sys.executable, "-m", "shepherd2d", "episode", "--scenario", str(path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert run.returncode == 2
    assert run.stderr.strip().count("\n") == 0
    assert f"obstacles: {MAX_OBSTACLES + 1} obstacles, the most allowed is" in run.stderr
    assert time.perf_counter() - start < 60


@pytest.mark.slow
def test_add_obstacle_counts_the_obstacles_still_to_appear():
    late = CircleObstacle(center=(400.0, 100.0), radius=3.0, appear_at=10)
    present = _many(MAX_OBSTACLES - 2)
    world = World(debie2021().replace(obstacles=(*present, late), max_steps=20), [0])
    world.add_obstacle(CircleObstacle(center=(450.0, 450.0), radius=3.0))  # the last place
    before = len(world.obstacles)
    with pytest.raises(ScenarioError, match=f"the most allowed is {MAX_OBSTACLES}"):
        world.add_obstacle(CircleObstacle(center=(440.0, 450.0), radius=3.0))
    assert len(world.obstacles) == before
