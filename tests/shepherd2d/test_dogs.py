"""Stalled steps, the dog's way out of corners, the geodesic input and the shipped maps."""

from __future__ import annotations

import dataclasses

import numpy as np

from policies import constant
from shepherd2d.metrics import STALLED_EPISODE_STEPS
from shepherd2d.runner import run_world
from shepherd2d.scenario import debie2021
from shepherd2d.world import World


def quiet_model(**changes):
    return dataclasses.replace(debie2021().model, e=0.0, p_graze=0.0, **changes)


def _grid_flock(n: int, x0: float, y0: float, spacing: float = 3.0) -> np.ndarray:
    side = int(np.ceil(np.sqrt(n)))
    return np.array([[x0 + spacing * (i % side), y0 + spacing * (i // side)] for i in range(n)])


def test_a_resting_dog_beside_a_still_flock_stalls_every_step():
    scenario = debie2021().replace(n_sheep=9, model=quiet_model(), max_steps=150)
    world = World(scenario, [0])
    # Sheep 3 m apart (beyond r_a): nothing moves them while the dog rests beyond r_s.
    world.set_state(0, sheep=_grid_flock(9, 300.0, 300.0), dogs=np.array([[100.0, 100.0]]))
    run_world(world, constant("rest"))
    (m,) = world.metrics()
    assert m.stalled_steps == m.steps == 150
    assert m.stalled and m.stalled_steps > STALLED_EPISODE_STEPS


def test_a_moving_episode_has_no_stalled_steps():
    scenario = debie2021().replace(n_sheep=9, model=quiet_model(), max_steps=150)
    world = World(scenario, [0])
    world.set_state(0, sheep=_grid_flock(9, 300.0, 300.0), dogs=np.array([[360.0, 360.0]]))
    run_world(world, constant("drive"))
    (m,) = world.metrics()
    assert m.drive == 150 and m.stalled_steps == 0 and not m.stalled


def test_stalled_steps_reach_the_json_and_the_results_columns():
    from evolve.study.sweep import RESULT_COLUMNS

    world = World(debie2021().replace(max_steps=5), [0])
    run_world(world, constant("rest"))
    assert "stalled_steps" in world.metrics()[0].to_dict()
    assert "stalled_steps" in RESULT_COLUMNS


def test_flock_pinned_in_the_far_corner_is_brought_out():
    """strombom2014 seed 103 used to end with the flock pinned in the corner (150, 150)
    and the dog frozen beside it: the driving point lay outside the paddock."""
    from policies import StrombomPolicy
    from shepherd2d.scenario import strombom2014

    world = World(strombom2014(), [103, 105])
    run_world(world, StrombomPolicy())
    for m in world.metrics():
        assert m.success and not m.stalled


def test_flank_point_replaces_a_driving_point_beyond_the_corner():
    from shepherd2d.observation import DRIVE

    scenario = debie2021().replace(n_sheep=9, model=quiet_model(r_s=1.0), max_steps=10)
    world = World(scenario, [0])
    flock = _grid_flock(9, 493.0, 493.0)  # GCM (496, 496): the point lies beyond
    world.set_state(0, sheep=flock, dogs=np.array([[470.0, 470.0]]))
    world.step(np.array([[DRIVE]]))
    target = world.target[0, 0]
    size, r = scenario.paddock_size, scenario.model.dog_radius
    assert np.all(target >= r) and np.all(target <= size - r)
    # Not the clamped corner: a flank point along one of the two walls, off the diagonal.
    assert abs(target[0] - target[1]) > 5.0


def test_open_ground_observation_is_the_straight_distance_bit_for_bit():
    import math

    world = World(debie2021().replace(perception_noise=0.3, max_steps=50), [0, 1])
    from policies import StrombomPolicy

    policy = StrombomPolicy()
    while not world.done:
        obs = world.observe()
        for k in range(2):
            cx, cy = obs.gcm[k, 0]
            # The kernel's hypot (as before the route) may differ from Python's in the last bit.
            straight = math.hypot(cx - obs.goal[0], cy - obs.goal[1])
            assert abs(obs.d_gcm_goal[k, 0] - straight) <= 2 * math.ulp(straight)
        world.step(policy(obs))
    for m in world.metrics():
        assert m.final_route_goal == m.final_gcm_goal


def test_behind_a_wall_the_input_is_the_route_length_and_continuous():
    from shepherd2d.scenario import load_scenario

    world = World(load_scenario("wall_gap").replace(max_steps=10), [0])
    gx, gy = world.scenario.goal
    # Above the wall at x = 100 the route runs through the gap (x 220-280).
    d = world.route_goal(100.0, 200.0)
    via_gap = np.hypot(250.0 - 100.0, 200.0 - 105.0) + np.hypot(250.0 - gx, 105.0 - gy)
    assert abs(d - via_gap) / via_gap < 0.05
    assert d > np.hypot(100.0 - gx, 200.0 - gy) + 50.0
    # Along a line across the paddock the route length never jumps by more than two cells.
    xs = np.linspace(5.0, 495.0, 400)
    ds = np.array([world.route_goal(x, 250.0) for x in xs])
    assert np.max(np.abs(np.diff(ds))) < 2 * world.route.cell + (xs[1] - xs[0])
    # Where the segment to the goal is clear, exactly the straight distance.
    assert world.route_goal(250.0, 50.0) == float(np.hypot(250.0 - gx, 50.0 - gy))


def test_nn_features_on_debie2021_do_not_depend_on_the_route_code():
    """Open ground: no route grid at all, so the features are the straight-line kernel's."""
    world = World(debie2021().replace(max_steps=5), [3])
    assert world.route.cells == 0
    plain = World(
        debie2021().replace(max_steps=5, model=dataclasses.replace(debie2021().model, route=False)),
        [3],
    )
    np.testing.assert_array_equal(world.observe().features, plain.observe().features)


NEW_MAPS = ("corridor", "u_trap", "broken_t", "dropped_wall")


def test_new_maps_are_shipped_valid_and_route_the_spawn_box_to_the_goal():
    from shepherd2d.route import route_cell
    from shepherd2d.scenario import example_names, load_scenario

    assert set(NEW_MAPS) <= set(example_names())
    for name in NEW_MAPS:
        scenario = load_scenario(name)  # validation runs here
        world = World(scenario, [0])
        if name == "dropped_wall":
            assert world.route.cells == 0 and not world.obstacles
            continue
        (lo, hi) = scenario.spawn
        for x in np.linspace(lo[0] + 20, hi[0] - 20, 5):
            for y in np.linspace(lo[1] + 20, hi[1] - 20, 5):
                u = route_cell(world.route, x, y)
                if world.route.free[u]:
                    assert world.route.reach[u], (name, x, y)


def test_dropped_wall_appears_and_the_dog_replans_to_the_goal():
    from policies import StrombomPolicy
    from shepherd2d.scenario import load_scenario

    scenario = load_scenario("dropped_wall").replace(max_steps=4000)
    world = World(scenario, [500, 501])
    policy = StrombomPolicy()
    while world.t < 701:
        world.step(policy(world.observe()))
    assert len(world.obstacles) == 1 and world.route.cells > 0
    run_world(world, policy)
    assert all(m.success for m in world.metrics())


def test_a_straggler_across_an_obstacle_is_pushed_towards_the_flock():
    """broken_t's stem between a straggler and the flock: the collecting point lies behind
    the straggler on the line from the first corner of its way round the stem."""
    from shepherd2d.observation import COLLECT
    from shepherd2d.scenario import load_scenario

    scenario = load_scenario("broken_t").replace(
        n_sheep=5, model=quiet_model(r_s=1.0), max_steps=10
    )
    world = World(scenario, [0])
    flock = np.array([[300.0, 300.0], [303.0, 300.0], [300.0, 303.0], [303.0, 303.0]])
    straggler = np.array([[200.0, 300.0]])  # left of the stem (x 245-255, y 170-400)
    world.set_state(0, sheep=np.r_[flock, straggler], dogs=np.array([[150.0, 300.0]]))
    world.step(np.array([[COLLECT]]))
    target = world.target[0, 0]
    # Behind the straggler from the stem's nearer (top) end, so below and left of it -- not
    # behind it on its own route to the goal (round the bar's left end: above and right).
    assert target[1] < straggler[0, 1] and target[0] < straggler[0, 0]


def test_a_flock_straddling_a_wall_is_gathered_on_one_side_before_driving():
    """broken_t's stem with half the flock either side: the GCM lies inside the stem, so
    the driving dog brings the sheep of the far side round to the GCM's nearer side."""
    from shepherd2d.observation import DRIVE
    from shepherd2d.scenario import load_scenario

    scenario = load_scenario("broken_t").replace(
        n_sheep=4, model=quiet_model(r_s=1.0), max_steps=10
    )
    world = World(scenario, [0])
    sheep = np.array([[238.0, 300.0], [238.0, 304.0], [263.0, 300.0], [263.0, 304.0]])
    world.set_state(0, sheep=sheep, dogs=np.array([[150.0, 300.0]]))  # GCM (250.5, 302)
    world.step(np.array([[DRIVE]]))
    target = world.target[0, 0]
    # Right of the stem is nearer: the dog goes behind a left-hand sheep, not to the
    # driving point behind the GCM.
    assert target[0] < 245.0 and np.linalg.norm(target - sheep[:2].mean(axis=0)) < 10.0
