"""What a drop does to the bodies in its way: after any drop every body's whole disc lies
outside every obstacle and inside the walls' margin, the next step moves no body further
than the physics allows, and a drop that leaves some body no free place is refused with
nothing changed -- in every episode of the batch."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shepherd2d.obstacles import CircleObstacle, Obstacle, PolygonObstacle
from shepherd2d.placement import OVERLAP_TOL
from shepherd2d.scenario import ScenarioError, debie2021, strombom2014
from shepherd2d.world import World

DRIVE = 0


def _solid(o: Obstacle) -> Any:
    if isinstance(o, CircleObstacle):
        return shapely.Point(o.center).buffer(o.radius, quad_segs=256)
    return shapely.Polygon(o.points)


def _radii(world: World) -> np.ndarray:
    m = world.scenario.model
    return np.r_[np.full(world.n_sheep, m.sheep_radius), np.full(world.n_dogs, m.dog_radius)]


def deepest(world: World) -> float:
    """How far the deepest disc of any episode reaches into an obstacle or past the walls'
    margin (m; <= 0: every body is clear), on shapely's geometry, not the world's."""
    size, radii, worst = world.scenario.paddock_size, _radii(world), -math.inf
    solids = [_solid(o) for o in world.obstacles]
    for e in range(world.n_episodes):
        for b, (x, y) in enumerate(world.pos[e]):
            r = radii[b]
            worst = max(worst, r - x, r - y, x - (size - r), y - (size - r))
            for s in solids:
                p = shapely.Point(x, y)
                gap = -s.exterior.distance(p) if s.contains(p) else s.exterior.distance(p)
                worst = max(worst, r - gap)
    return worst


def assert_clear(world: World) -> None:
    # the circles are 1024-gons here: allow their chord error
    assert deepest(world) <= OVERLAP_TOL + 2e-3, "a body reaches into an obstacle or a wall"


def next_step_excess(world: World) -> float:
    """Steps once (every dog driving) and returns the largest move of any body beyond the
    largest displacement the rules asked of its episode's bodies."""
    before = world.pos.copy()
    world.step(np.full((world.n_episodes, world.n_dogs), DRIVE))
    moved = np.linalg.norm(world.pos - before, axis=2)
    asked = np.linalg.norm(world.desired_displacement, axis=2).max(axis=1)
    return float((moved - asked[:, None]).max())


def bound(world: World) -> float:
    """The documented bound on what the engine adds to the largest requested move."""
    return 2.0 * world.scenario.model.max_substep_travel


def test_a_rock_dropped_on_sheep_against_a_wall_moves_them_clear():
    """The issue's first case: the old push-out sent the sheep into the wall and the walls
    clamped them back under the rock (centres 5.5 m deep); the physics then flung one."""
    world = World(debie2021().replace(n_sheep=20, max_steps=100), [0, 1])
    flock = np.stack([np.full(20, 0.6), np.linspace(100.0, 120.0, 20)], axis=1)
    for e in range(2):
        world.set_state(e, sheep=flock)
    world.step(np.full((2, 1), DRIVE))  # the bodies have velocities now
    before = world.sheep[0].copy()
    world.add_obstacle(CircleObstacle(center=(3.0, 110.0), radius=12.0))
    assert_clear(world)
    moved = np.flatnonzero(np.abs(world.sheep[0] - before).max(axis=1) > 0)
    assert len(moved) == 20
    at = {tuple(b.position): b for b in world.spaces[0].bodies}
    for b in moved:  # a moved body starts at rest: nothing carries it on
        assert tuple(at[tuple(world.sheep[0, b])].velocity) == (0.0, 0.0)
    assert next_step_excess(world) <= bound(world)
    assert_clear(world)


def test_a_rock_dropped_next_to_a_rock_keeps_the_sheep_out_of_both():
    """The issue's second case: pushed out of the new rock, sheep landed 2.4 m deep in the
    old one."""
    old = CircleObstacle(center=(200.0, 200.0), radius=10.0)
    world = World(debie2021().replace(n_sheep=20, max_steps=100, obstacles=(old,)), [0])
    sheep = np.stack([np.full(20, 210.8), np.linspace(196.0, 204.0, 20)], axis=1)
    world.set_state(0, sheep=sheep)
    world.add_obstacle(CircleObstacle(center=(220.0, 200.0), radius=10.0))
    assert_clear(world)
    assert next_step_excess(world) <= bound(world)


def test_an_l_shape_and_overlapping_obstacles_dropped_on_a_crowd():
    world = World(strombom2014().replace(n_sheep=30, max_steps=100).with_dogs(2), [3, 4, 5])
    ell = PolygonObstacle(
        points=(
            (100.0, 100.0),
            (150.0, 100.0),
            (150.0, 108.0),
            (108.0, 108.0),
            (108.0, 150.0),
            (100.0, 150.0),
        )
    )
    for obstacle in (
        CircleObstacle(center=(125.0, 125.0), radius=14.0),
        ell,
        CircleObstacle(center=(140.0, 140.0), radius=12.0),  # over the L's corner and a wall
    ):
        world.add_obstacle(obstacle)
        assert_clear(world)
    # a crowd moved into one pocket spreads: no two sheep land on one spot
    for e in range(3):
        gaps = np.linalg.norm(world.sheep[e][:, None] - world.sheep[e][None], axis=2)
        assert gaps[np.triu_indices(30, 1)].min() > 1e-3
    assert next_step_excess(world) <= bound(world)
    assert_clear(world)


def test_a_timed_obstacle_moves_bodies_clear_when_it_drops():
    sc = debie2021().replace(n_sheep=20, max_steps=50)
    centre = World(sc, [0]).sheep[0].mean(axis=0)
    rock = CircleObstacle(center=tuple(centre), radius=30.0, appear_at=3)
    world = World(sc.replace(obstacles=(rock,)), [0])
    for _ in range(3):
        world.step(np.full((1, 1), DRIVE))
    assert world.obstacles == []
    world.step(np.full((1, 1), DRIVE))
    assert world.obstacles == [rock]
    assert_clear(world)


def _boxed_in(episodes: int) -> tuple[World, PolygonObstacle]:
    """A world whose dog (radius 10) can stand nowhere once the polygon covers all of the
    paddock but an 18 m corner at the goal (which still holds the sheep)."""
    sc = strombom2014()
    model = sc.model.__class__(**{**sc.model.__dict__, "dog_radius": 10.0})
    world = World(sc.replace(model=model, max_steps=50), list(range(episodes)))
    cover = PolygonObstacle(
        points=((18.0, 0.0), (150.0, 0.0), (150.0, 150.0), (0.0, 150.0), (0.0, 18.0), (18.0, 18.0))
    )
    return world, cover


def test_a_drop_that_leaves_a_body_no_free_place_is_refused_and_changes_nothing():
    world, cover = _boxed_in(2)
    before = world.pos.copy()
    shapes = [len(space.shapes) for space in world.spaces]
    route, geometry = world.route, world._geometry
    with pytest.raises(ScenarioError) as info:
        world.add_obstacle(cover)
    message = str(info.value)
    assert message.startswith("add_obstacle: obstacle: leaves no free place for dog 0")
    assert "\n" not in message
    # episode 0's sheep had their places worked out before its dog failed: none moved
    assert np.array_equal(world.pos, before)
    assert world.obstacles == []
    assert [len(space.shapes) for space in world.spaces] == shapes
    assert world.route is route and world._geometry is geometry
    world.step(np.full((2, 1), DRIVE))  # and the world runs on
    assert world.t == 1


def test_set_state_refuses_a_disc_that_reaches_into_an_obstacle():
    world = World(debie2021().replace(n_sheep=1), [0])
    world.add_obstacle(CircleObstacle(center=(250.0, 100.0), radius=10.0))
    before = world.pos.copy()
    with pytest.raises(ValueError, match=r"sheep\[0\].*inside an obstacle.*radius 0.5"):
        world.set_state(0, sheep=np.array([[260.3, 100.0]]))  # centre outside, disc not
    assert np.array_equal(world.pos, before)
    world.set_state(0, sheep=np.array([[260.6, 100.0]]))  # clear by 0.1 m: accepted


def test_restarted_episodes_among_dropped_obstacles_start_clear():
    world = World(debie2021().replace(n_sheep=3, max_steps=50), [0, 1])
    world.add_obstacle(CircleObstacle(center=(250.0, 250.0), radius=180.0))  # the spawn box
    world.restart_episodes([0], [7])
    assert_clear(world)


def test_a_drop_whose_old_push_out_is_clear_moves_bodies_as_it_always_did():
    """Where the push-out beyond the new obstacle's nearest edge leaves a body clear of
    everything, that is where it goes (so the shipped maps' seeded drops are unchanged),
    and a body the obstacle does not touch stays put."""
    from shepherd2d.scenario import load_scenario

    for sc in (debie2021(), load_scenario("rocks")):
        world = World(sc, [5, 6])
        # on the sheep farthest from the map's obstacles, over its neighbours too
        far = [
            min(math.dist(p, o.bounds()[:2]) for o in sc.obstacles) if sc.obstacles else 0
            for p in world.sheep[0]
        ]
        centre = world.sheep[0][int(np.argmax(far))] + (1.0, 0.5)
        rock = CircleObstacle(center=tuple(centre), radius=6.0)
        before = world.pos.copy()
        world.add_obstacle(rock)
        radii = _radii(world)
        for e in range(2):
            for b, p in enumerate(before[e]):
                if rock.contains(p, radii[b]):
                    q = rock.nearest_exterior(p, radii[b] + 0.05)
                    q = np.clip(q, radii[b], sc.paddock_size - radii[b])
                    assert np.array_equal(world.pos[e, b], q)
                else:
                    assert np.array_equal(world.pos[e, b], p)
        assert not np.array_equal(world.pos, before)
        assert_clear(world)


# ---------------------------------------------------------------- fuzzing the drop geometry

DROPS = settings(
    max_examples=40,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


@st.composite
def hostile_drops(draw: Any) -> list[tuple[str, tuple[float, ...]]]:
    """Circles, boxes and L-shapes aimed at a body or at a wall, 1-4 of them."""
    out = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["circle", "box", "ell"]))
        target = draw(st.sampled_from(["body", "wall"]))
        size = draw(st.floats(2.5, 30.0))
        angle = draw(st.floats(0.0, 2.0 * math.pi))
        jitter = (draw(st.floats(-3.0, 3.0)), draw(st.floats(-3.0, 3.0)))
        out.append((kind, (target == "wall", size, angle, *jitter, draw(st.integers(0, 99)))))
    return out


def _drop(world: World, kind: str, args: tuple[float, ...]) -> Obstacle:
    at_wall, size, angle, jx, jy, pick = args
    b = int(pick) % (world.n_sheep + world.n_dogs)
    p = world.pos[int(pick) % world.n_episodes, b] + (jx, jy)
    if at_wall:  # the nearest wall, the obstacle reaching past it
        s = world.scenario.paddock_size
        side = int(np.argmin([p[0], p[1], s - p[0], s - p[1]]))
        p[side % 2] = (s if side >= 2 else 0.0) + (1 if side >= 2 else -1) * 0.3 * size
    if kind == "circle":
        return CircleObstacle(center=(float(p[0]), float(p[1])), radius=max(2.0, size))
    c, s_ = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s_], [s_, c]])
    if kind == "box":
        half = np.array([size, max(2.5, size / 3)])
        shape = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float) * half
    else:  # an L whose inner corner lies near the target
        t = max(4.5, size / 4)
        arm = max(size, 3.0 * t)
        shape = np.array([[0, 0], [arm, 0], [arm, t], [t, t], [t, arm], [0, arm]], float)
        shape -= [0.5 * t, 0.5 * t]
    return PolygonObstacle(points=tuple(map(tuple, p + shape @ rot.T)))


@pytest.mark.slow
@DROPS
@given(hostile_drops())
def test_hostile_drops_leave_every_body_clear(drops):
    world = World(strombom2014().replace(n_sheep=20, max_steps=100).with_dogs(2), [0, 1])
    for kind, args in drops:
        try:
            obstacle = _drop(world, kind, args)
        except ValueError:
            continue  # not a valid outline: not a drop
        before = world.pos.copy()
        present = list(world.obstacles)
        try:
            world.add_obstacle(obstacle)
        except ScenarioError:
            assert np.array_equal(world.pos, before) and world.obstacles == present
            continue
        assert_clear(world)
        assert next_step_excess(world) <= bound(world)
        assert_clear(world)


# ---------------------------------------------------------------- the hard-wall projection


def test_keep_out_gets_a_body_out_of_a_fence_that_meets_the_wall():
    """Pushed out of the fence towards the wall and clamped back in, in turn, the old
    projection left the body inside the fence (corridor's fence, at noise 1.0); now it
    lands at the nearest admissible point."""
    from shepherd2d.geometry import keep_out

    fence = PolygonObstacle(points=((0.0, 100.0), (440.0, 100.0), (440.0, 110.0), (0.0, 110.0)))
    sc = debie2021().replace(obstacles=(fence,))
    geo = World(sc, [0])._geometry
    for q in ((0.6, 105.0), (0.5, 108.5), (3.0, 101.0)):
        x, y = keep_out(*q, 0.5, sc.paddock_size, geo)
        assert x >= 0.5 and not fence.contains(np.array([x, y]), 0.5 - 1e-9)
        assert math.dist(q, (x, y)) < 6.0  # out of the nearer side


def test_putting_a_body_back_never_moves_it_further_than_it_came():
    """keep_out_from (what enforce_bounds uses) at random points under a rock that reaches
    past the wall, each reached from an admissible start: the answer is admissible and no
    farther from the point than the start was."""
    from shepherd2d.geometry import keep_out_from

    rock = CircleObstacle(center=(149.9, 143.4), radius=5.2)  # past the right wall
    box = PolygonObstacle(points=((147.9, 134.7), (137.3, 131.6), (145.0, 105.5), (155.5, 108.6)))
    sc = strombom2014().replace(obstacles=(rock, box))
    geo = World(sc, [0])._geometry
    size, r = sc.paddock_size, 0.75
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(3000):
        a = rng.uniform(125.0, 150.0, 2)
        q = a + rng.normal(0.0, 1.5, 2)
        if not (r <= a[0] <= size - r and r <= a[1] <= size - r):
            continue
        if rock.contains(a, r) or box.contains(a, r):
            continue
        x, y = keep_out_from(*q, *a, r, size, geo)
        assert r <= x <= size - r and r <= y <= size - r
        assert not rock.contains(np.array([x, y]), r - 1e-6)
        assert not box.contains(np.array([x, y]), r - 1e-6)
        assert math.dist(q, (x, y)) <= math.dist(q, a) + 1e-9
        checked += 1
    assert checked > 1000
