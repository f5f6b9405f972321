"""Physics invariants, determinism and hand-computed cases of the world."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from policies import StrombomPolicy, constant
from shepherd2d.observation import COLLECT, DRIVE, REST, Decision
from shepherd2d.obstacles import CircleObstacle, PolygonObstacle
from shepherd2d.reference import sheep_displacement
from shepherd2d.runner import run_episodes, run_world
from shepherd2d.scenario import debie2021, load_scenario
from shepherd2d.world import World

SLOP = 0.15  # chipmunk lets contacts overlap by collision_slop (0.1 m) before pushing back


def quiet_model(**changes):
    """Table I without the random terms, so one step can be computed by hand."""
    return dataclasses.replace(debie2021().model, e=0.0, p_graze=0.0, **changes)


def _check_invariants(world: World) -> None:
    sc = world.scenario
    model = sc.model
    assert np.all(np.isfinite(world.pos))
    radii = np.r_[
        np.full(world.n_sheep, model.sheep_radius), np.full(world.n_dogs, model.dog_radius)
    ]
    lo = radii[None, :, None] - SLOP
    hi = sc.paddock_size - radii[None, :, None] + SLOP
    assert np.all(world.pos >= lo) and np.all(world.pos <= hi), "a body left the paddock"
    for obstacle in world.obstacles:
        for k in range(world.n_episodes):
            for b in range(world.pos.shape[1]):
                assert not obstacle.contains(world.pos[k, b], radii[b] - SLOP), (
                    f"body {b} of episode {k} inside {obstacle} at step {world.t}"
                )


@pytest.mark.slow
@pytest.mark.parametrize("scenario_name", ["rocks", "wall_gap", "l_wall"])
def test_no_body_leaves_paddock_or_enters_obstacle_at_full_noise(scenario_name):
    scenario = load_scenario(scenario_name).replace(
        actuation_noise=1.0, perception_noise=1.0, max_steps=2000
    )
    world = World(scenario, [0, 1])
    run_world(world, StrombomPolicy(), on_step=_check_invariants)
    assert world.t == 2000 or world.success.all()


def test_literal_noise_never_tunnels_through_walls():
    # Literal Eq. 15 at level 1 asks for steps of tens of metres: sub-steps must catch them.
    base = load_scenario("wall_gap")
    scenario = base.replace(
        actuation_noise=1.0,
        max_steps=150,
        dog_start=((250.0, 130.0),),
        model=dataclasses.replace(base.model, noise_model="literal"),
    )
    world = World(scenario, [0])
    steps_before = []

    def check(w: World) -> None:
        steps_before.append(int(w._substeps.max()))
        _check_invariants(w)

    run_world(world, StrombomPolicy(), on_step=check)
    assert max(steps_before) > 10  # the big steps really happened and were split


def test_same_seed_same_trace_and_batched_equals_single():
    scenario = debie2021().replace(actuation_noise=0.5, perception_noise=0.3, max_steps=400)
    a = run_episodes(scenario, StrombomPolicy(), [7], trace=True)
    b = run_episodes(scenario, StrombomPolicy(), [7], trace=True)
    assert np.array_equal(a[1].sheep, b[1].sheep) and np.array_equal(a[1].dog, b[1].dog)
    batched, trace = run_episodes(scenario, StrombomPolicy(), [7, 8, 9], trace=True)
    assert np.array_equal(trace.sheep, a[1].sheep)
    for seed, metrics in zip([7, 8, 9], batched, strict=True):
        alone, _ = run_episodes(scenario, StrombomPolicy(), [seed])
        assert alone[0] == metrics
    other, _ = run_episodes(scenario, StrombomPolicy(), [8])
    assert other[0] != a[0][0]  # different seeds give different episodes


def test_noise_level_zero_is_the_noise_free_model():
    base = debie2021().replace(max_steps=300)
    traces = []
    for model in ("displacement", "literal", "heading", "influence", "calibrated"):
        sc = base.replace(model=dataclasses.replace(base.model, noise_model=model))
        traces.append(run_episodes(sc, StrombomPolicy(), [5], trace=True)[1].sheep)
    for other in traces[1:]:
        assert np.array_equal(traces[0], other)
    noisy = base.replace(actuation_noise=0.1)
    assert not np.array_equal(
        traces[0], run_episodes(noisy, StrombomPolicy(), [5], trace=True)[1].sheep
    )


def _one_sheep_world(model, sheep, dog, heading=(1.0, 0.0)):
    scenario = debie2021().replace(n_sheep=1, model=model, max_steps=10)
    world = World(scenario, [0])
    world.set_state(0, sheep=np.array([sheep]), dogs=np.array([dog]), heading=np.array([heading]))
    return world


def test_one_sheep_heading_by_hand():
    # N = 1: no neighbours, so H = h * previous heading + rho_s * unit away from the dog.
    model = quiet_model()
    world = _one_sheep_world(model, (100.0, 100.0), (100.0, 80.0))
    world.step(np.array([[REST]]))
    expected = np.array([0.5, 1.0]) / math.hypot(0.5, 1.0) * model.delta
    np.testing.assert_allclose(world.desired_displacement[0, 0], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(world.sheep[0, 0], np.array([100.0, 100.0]) + expected, atol=1e-9)
    np.testing.assert_allclose(world.dogs[0, 0], (100.0, 80.0), atol=1e-12)  # resting


def test_sheep_beyond_detection_distance_stays_put():
    world = _one_sheep_world(quiet_model(), (300.0, 300.0), (100.0, 100.0))
    world.step(np.array([[REST]]))
    np.testing.assert_array_equal(world.desired_displacement[0, 0], [0.0, 0.0])


def test_kernel_matches_numpy_reference_for_a_flock():
    model = quiet_model()
    scenario = debie2021().replace(model=model, max_steps=10)
    world = World(scenario, [11])
    rng = np.random.default_rng(2)
    sheep = rng.uniform(200, 215, size=(20, 2))  # tight: repulsion and attraction both act
    heading = rng.normal(size=(20, 2))
    heading /= np.linalg.norm(heading, axis=1, keepdims=True)
    dogs = np.array([[190.0, 180.0]])
    world.set_state(0, sheep=sheep, dogs=dogs, heading=heading)
    world.step(np.array([[REST]]))
    expected, _ = sheep_displacement(sheep, dogs, heading, model)
    np.testing.assert_allclose(world.desired_displacement[0, :20], expected, atol=1e-12)
    for n in (3, 7):
        limited = dataclasses.replace(model, n_neighbours=n)
        w = World(scenario.replace(model=limited), [11])
        w.set_state(0, sheep=sheep, dogs=dogs, heading=heading)
        w.step(np.array([[REST]]))
        ref, _ = sheep_displacement(sheep, dogs, heading, limited)
        np.testing.assert_allclose(w.desired_displacement[0, :20], ref, atol=1e-12)


def test_drive_and_collect_points_by_hand():
    model = quiet_model(r_s=1.0)  # sheep ignore the dog: the targets stay where we put them
    scenario = debie2021().replace(n_sheep=4, model=model, max_steps=10)
    sheep = np.array([[300.0, 300.0], [304.0, 300.0], [300.0, 304.0], [340.0, 330.0]])
    gcm = sheep.mean(axis=0)
    world = World(scenario, [0])
    world.set_state(0, sheep=sheep, dogs=np.array([[100.0, 100.0]]))
    world.step(np.array([[DRIVE]]))
    away = gcm / np.linalg.norm(gcm)  # goal at the origin
    np.testing.assert_allclose(world.target[0, 0], gcm + model.r_a * math.sqrt(4) * away, atol=1e-9)
    world = World(scenario, [0])
    world.set_state(0, sheep=sheep, dogs=np.array([[100.0, 100.0]]))
    world.step(np.array([[COLLECT]]))
    straggler = sheep[3]
    behind = (straggler - gcm) / np.linalg.norm(straggler - gcm)
    np.testing.assert_allclose(world.target[0, 0], straggler + model.r_a * behind, atol=1e-9)
    # The dog heads straight for the target at speed delta_s (no angular noise here).
    step = world.dogs[0, 0] - np.array([100.0, 100.0])
    to_target = world.target[0, 0] - np.array([100.0, 100.0])
    np.testing.assert_allclose(
        step, model.delta_s * to_target / np.linalg.norm(to_target), atol=1e-9
    )


@pytest.mark.parametrize(("gap", "moves"), [(5.5, False), (6.5, True)])
def test_dog_holds_still_within_three_r_a_of_a_sheep(gap, moves):
    model = quiet_model(r_s=1.0)  # 3 * r_a = 6 m
    world = _one_sheep_world(model, (200.0, 200.0 + gap), (200.0, 200.0))
    world.step(np.array([[DRIVE]]))
    travelled = float(np.linalg.norm(world.desired_displacement[0, 1]))
    assert (travelled > 1.0) is moves


def test_target_outside_paddock_is_clamped():
    model = quiet_model(r_s=1.0)
    scenario = debie2021().replace(n_sheep=1, model=model, max_steps=10)
    world = World(scenario, [0])
    # Straggler logic with one sheep: the collect point is the sheep itself; drive point
    # lies behind the flock, away from the goal, i.e. beyond the top-right wall here.
    world.set_state(0, sheep=np.array([[498.0, 498.0]]), dogs=np.array([[300.0, 300.0]]))
    world.step(np.array([[DRIVE]]))
    assert np.all(world.target[0, 0] <= 500.0 - model.dog_radius + 1e-12)


def test_dog_goes_around_a_wall_to_a_target_behind_it():
    model = quiet_model(r_s=1.0)
    wall = PolygonObstacle(points=((150.0, 100.0), (350.0, 100.0), (350.0, 110.0), (150.0, 110.0)))
    scenario = debie2021().replace(n_sheep=1, model=model, max_steps=600, obstacles=(wall,))
    world = World(scenario, [0])
    world.set_state(0, sheep=np.array([[250.0, 200.0]]), dogs=np.array([[250.0, 20.0]]))
    policy = constant("collect")
    closest = math.inf
    while not world.done:
        world.step(policy(world.observe()))
        closest = min(closest, float(np.linalg.norm(world.dogs[0, 0] - world.sheep[0, 0])))
        _check_invariants(world)
    assert closest < 7.0, "the dog stayed stuck behind the wall"


def test_target_inside_obstacle_is_moved_out():
    model = quiet_model(r_s=1.0)
    rock = CircleObstacle(center=(300.0, 300.0), radius=20.0)
    scenario = debie2021().replace(n_sheep=2, model=model, max_steps=10, obstacles=(rock,))
    world = World(scenario, [0])
    # Two sheep either side of the rock: their GCM (the drive point's base) is inside it.
    world.set_state(
        0, sheep=np.array([[270.0, 300.0], [330.0, 300.0]]), dogs=np.array([[100.0, 100.0]])
    )
    world.step(np.array([[DRIVE]]))
    assert not rock.contains(world.target[0, 0], model.dog_radius)


def test_dropped_obstacle_pushes_bodies_out_and_can_be_removed():
    scenario = debie2021().replace(max_steps=100)
    world = World(scenario, [0, 1])
    centre = world.sheep[0].mean(axis=0)
    rock = CircleObstacle(center=tuple(centre), radius=40.0)
    world.add_obstacle(rock)
    for k in range(2):
        for p in world.pos[k]:
            assert not rock.contains(p, scenario.model.sheep_radius - SLOP)
    for _ in range(20):
        world.step(StrombomPolicy()(world.observe()))
        _check_invariants(world)
    world.remove_obstacle(rock)
    assert world.obstacles == []
    assert all(len(space.shapes) == 4 + world.n_sheep + world.n_dogs for space in world.spaces)
    with pytest.raises(ValueError, match="not in the world"):
        world.remove_obstacle(rock)


def test_obstacle_appears_at_its_step():
    rock = CircleObstacle(center=(250.0, 250.0), radius=30.0, appear_at=5)
    scenario = debie2021().replace(max_steps=50, obstacles=(rock,))
    world = World(scenario, [0])
    for _ in range(5):
        assert world.obstacles == []
        world.step(np.array([[REST]]))
    world.step(np.array([[REST]]))
    assert world.obstacles == [rock]
    for p in world.pos[0]:
        assert not rock.contains(p, scenario.model.sheep_radius - SLOP)


def test_arrays_support_several_dogs():
    scenario = debie2021().replace(n_dogs=2, dog_start=((0.0, 0.0), (10.0, 0.0)), max_steps=200)
    metrics, trace = run_episodes(scenario, StrombomPolicy(), [0, 1], trace=True)
    assert trace.dog.shape == (201, 2, 2) and trace.behaviour.shape == (200, 2)
    assert metrics[0].drive + metrics[0].collect + metrics[0].rest == 2 * metrics[0].steps


def test_metrics_count_behaviours_switches_and_path():
    scenario = debie2021().replace(max_steps=30)
    world = World(scenario, [0])
    plan = [DRIVE] * 10 + [REST] * 10 + [COLLECT] * 10
    start = world.dogs[0, 0].copy()
    path = 0.0
    for b in plan:
        before = world.dogs[0, 0].copy()
        world.step(Decision(behaviour=np.array([[b]])))
        path += float(np.linalg.norm(world.dogs[0, 0] - before))
    m = world.metrics()[0]
    assert (m.drive, m.rest, m.collect, m.switches, m.steps) == (10, 10, 10, 2, 30)
    assert m.dog_path == pytest.approx(path, rel=1e-12)
    assert not np.allclose(world.dogs[0, 0], start)
    assert not m.success


def test_success_terminates_when_flock_starts_in_goal():
    scenario = debie2021().replace(spawn=((5.0, 5.0), (15.0, 15.0)), goal_radius=30.0)
    metrics, _ = run_episodes(scenario, constant("rest"), [0])
    assert metrics[0].success and metrics[0].steps == 1


def test_bad_behaviour_is_refused():
    world = World(debie2021(), [0])
    with pytest.raises(ValueError, match="behaviour"):
        world.step(np.array([[3]]))
    with pytest.raises(ValueError, match="shape"):
        world.step(np.array([0, 0]))


def _stepped(world: World, steps: int, policy=None) -> World:
    policy = StrombomPolicy() if policy is None else policy
    for _ in range(steps):
        world.step(policy(world.observe()))
    return world


SWITCH_STEP = 300
"""When the noise changes mid-episode: the dog has reached the flock by then."""


def test_set_noise_applies_from_the_next_step_and_keeps_the_state():
    """Changed mid-episode (the dog at the flock, so that the noise acts on the sheep it
    pushes), the noise drives the very next step."""
    from shepherd2d.kernel_params import param_vector

    noisy = debie2021().replace(actuation_noise=0.6)
    world = _stepped(World(debie2021(), [3, 4]), SWITCH_STEP)
    control = _stepped(World(debie2021(), [3, 4]), SWITCH_STEP)
    pos, heading, rng = world.pos.copy(), world.heading.copy(), world.rng.copy()
    world.set_noise(actuation=0.6)
    assert world.scenario == noisy and np.array_equal(world.params, param_vector(noisy))
    assert np.array_equal(world.pos, pos) and np.array_equal(world.heading, heading)
    assert np.array_equal(world.rng, rng) and world.t == SWITCH_STEP
    _stepped(world, 1)
    _stepped(control, 1)
    assert not np.array_equal(world.desired_displacement, control.desired_displacement)
    # A world whose scenario had the new noise from the start, run noise-free to the same
    # state, goes on exactly as the changed one.
    twin = World(noisy, [3, 4])
    twin.set_noise(actuation=0.0)
    _stepped(twin, SWITCH_STEP)
    twin.set_noise(actuation=0.6)
    assert np.array_equal(twin.params, param_vector(noisy)) and twin.scenario == noisy
    _stepped(twin, 1)
    for _ in range(60):
        assert np.array_equal(world.pos, twin.pos) and np.array_equal(world.rng, twin.rng)
        _stepped(world, 1)
        _stepped(twin, 1)


def test_set_noise_changes_the_perception_from_the_next_draw():
    world = World(debie2021(), [0])
    drawn = world.observe()
    assert np.array_equal(drawn.perceived[0, 0], world.sheep[0])  # no perception noise
    world.set_noise(perception=0.5)
    assert world.scenario.perception_noise == 0.5 and world.scenario.actuation_noise == 0.0
    assert world.observe() is drawn  # this step's view is kept, not drawn again
    _stepped(world, 1)
    assert not np.array_equal(world.observe().perceived[0, 0], world.sheep[0])


@pytest.mark.parametrize(
    "changes",
    [
        {"actuation": 1.5},
        {"actuation": -0.1},
        {"actuation": math.nan},
        {"actuation": math.inf},
        {"actuation": "0.5"},
        {"actuation": True},
        {"perception": 2.0},
        {"actuation": 0.5, "perception": -1.0},  # one bad level: neither is applied
    ],
)
def test_set_noise_refuses_bad_levels_and_changes_nothing(changes):
    from shepherd2d.scenario import ScenarioError

    world = _stepped(World(debie2021(), [0]), 5)
    scenario, params = world.scenario, world.params.copy()
    with pytest.raises(ScenarioError, match="noise"):
        world.set_noise(**changes)
    assert world.scenario is scenario and np.array_equal(world.params, params)


def test_set_noise_without_levels_changes_nothing():
    world = World(debie2021(), [0])
    scenario, params = world.scenario, world.params.copy()
    world.set_noise()
    assert world.scenario is scenario and np.array_equal(world.params, params)


def test_stage_times_leave_the_trajectory_bit_identical():
    from shepherd2d.world import StageTimes

    scenario = load_scenario("rocks").replace(actuation_noise=0.6, perception_noise=0.3)
    plain, timed = World(scenario, [0, 1, 2]), World(scenario, [0, 1, 2])
    policy = StrombomPolicy()
    times = StageTimes()
    for _ in range(200):
        plain.step(policy(plain.observe()))
        timed.step(policy(timed.observe(stage_times=times)), stage_times=times)
        assert np.array_equal(plain.pos, timed.pos)
    assert np.array_equal(plain.rng, timed.rng) and plain.metrics() == timed.metrics()
    assert times.perceive > 0 and times.displacements > 0
    assert 0 < times.engine <= times.physics


def test_step_draws_and_times_the_perception_nobody_asked_for():
    from shepherd2d.world import StageTimes

    world, times = World(debie2021(), [0]), StageTimes()
    world.step(np.zeros((1, 1), dtype=np.int64), stage_times=times)
    assert times.perceive > 0 and world.t == 1


def test_stage_times_must_be_a_stage_clock():
    world = World(debie2021(), [0])
    with pytest.raises(TypeError, match="stage_times"):
        world.step(np.zeros((1, 1), dtype=np.int64), stage_times={"physics": 0.0})
    assert world.t == 0 and int(world.steps.sum()) == 0
