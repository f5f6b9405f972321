"""Exact world snapshots: restore-then-step is bit for bit never having snapshotted."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pymunk
import pytest

from policies import StrombomPolicy
from shepherd2d._engine import support
from shepherd2d.obstacles import CircleObstacle
from shepherd2d.scenario import debie2021, load_scenario
from shepherd2d.snapshot import (
    EPISODE_ARRAYS,
    LOCAL_ARRAYS,
    SCRATCH_ARRAYS,
    WorldSnapshot,
    snapshot_support,
)
from shepherd2d.world import World

SUPPORT = snapshot_support()
# Skipped only on a pymunk release nobody verified snapshots on; on a verified one (the
# pinned release) a refusal fails every test here instead of hiding the broken feature.
pytestmark = pytest.mark.skipif(
    not SUPPORT[0] and pymunk.version not in support.verified("snapshots"), reason=SUPPORT[1]
)

STROMBOM = StrombomPolicy()


def scenario(name: str, reading: str = "displacement", dogs: int = 1, steps: int = 400):
    if name == "rocks_early":  # rocks with its timed rock dropping at step 150
        base = load_scenario("rocks")
        obstacles = tuple(
            dataclasses.replace(o, appear_at=150) if o.appear_at else o for o in base.obstacles
        )
        base = base.replace(obstacles=obstacles)
    elif name == "debie2021":
        base = debie2021()
    else:
        base = load_scenario(name)
    sc = base.replace(
        actuation_noise=0.5,
        perception_noise=0.3,
        max_steps=steps,
        model=dataclasses.replace(base.model, noise_model=reading),
    )
    return sc.with_dogs(dogs) if dogs > 1 else sc


def decide(world: World, how: str):
    """The decisions of a step: a function of the world's step and observation only, so
    a rewound world is given the same ones again."""
    if how == "strombom":
        return STROMBOM(world.observe())
    rng = np.random.default_rng(world.t)
    if how == "random_shared":  # the same choice in every episode (branches stay alike)
        return np.repeat(rng.integers(0, 3, size=(1, world.n_dogs)), world.n_episodes, axis=0)
    return rng.integers(0, 3, size=(world.n_episodes, world.n_dogs))


def run(world: World, until: int, how: str) -> None:
    while world.t < until and not world.done:
        world.step(decide(world, how))


def state(world: World, episodes=None) -> tuple:
    """What must match: every per-episode array, the step counter, the metrics."""
    rows = slice(None) if episodes is None else list(episodes)
    arrays = tuple(getattr(world, name)[rows].tobytes() for name in EPISODE_ARRAYS)
    metrics = world.metrics()
    chosen = metrics if episodes is None else [metrics[e] for e in episodes]
    return arrays, [dataclasses.replace(m, seed=0) for m in chosen]


CASES = [
    ("debie2021", "displacement", 1, "strombom", 150),
    ("debie2021", "heading", 3, "random", 150),
    ("rocks_early", "displacement", 1, "strombom", 100),  # the rock drops after the snapshot
    ("rocks_early", "heading", 1, "strombom", 200),  # ... and before it
    ("wall_gap", "heading", 1, "strombom", 150),
    ("wall_gap", "displacement", 3, "random", 150),
]


@pytest.mark.parametrize("observed", [True, False])
@pytest.mark.parametrize(("name", "reading", "dogs", "how", "at"), CASES)
def test_restore_then_step_is_never_having_snapshotted(name, reading, dogs, how, at, observed):
    sc = scenario(name, reading, dogs)
    seeds = [3, 11, 29]
    straight = World(sc, seeds)
    run(straight, sc.max_steps, how)

    world = World(sc, seeds)
    run(world, at, how)
    if observed:
        world.observe()
    snap = world.snapshot()
    run(world, at + 120, "random")  # another future, through the drop for rocks_early
    world.restore(snap)
    assert world.t == at
    run(world, sc.max_steps, how)
    assert state(world) == state(straight)


@pytest.mark.parametrize(("name", "dogs"), [("debie2021", 1), ("rocks_early", 3), ("wall_gap", 1)])
def test_one_episode_branched_into_other_slots_continues_as_the_original(name, dogs):
    sc = scenario(name, dogs=dogs)
    seeds = [5, 6, 7, 8]
    straight = World(sc, seeds)
    run(straight, sc.max_steps, "random_shared")

    world = World(sc, seeds)
    run(world, 180, "random_shared")
    world.restore(world.snapshot([2]), into=[0, 1, 3])  # slot 2 keeps running untouched
    assert len({state(world, [e])[0] for e in range(4)}) == 1
    run(world, sc.max_steps, "random_shared")
    for e in range(4):
        assert state(world, [e]) == state(straight, [2])


def test_a_partial_restore_leaves_the_other_episodes_as_they_would_have_been():
    sc = scenario("debie2021")
    seeds = [1, 2, 3]
    straight = World(sc, seeds)
    run(straight, 300, "strombom")
    world = World(sc, seeds)
    run(world, 100, "strombom")
    snap = world.snapshot([1])
    run(world, 300, "strombom")
    world.restore(snap)  # episode 1 goes back 200 steps; 0 and 2 are not touched
    assert world.t == 300 and world.steps[1] == 100
    # The restore drew this step's perception of 0 and 2 (as the next observe would, from
    # the same streams): from here on they go as they would have.
    straight.observe()
    assert state(world, [0, 2]) == state(straight, [0, 2])
    run(world, 400, "strombom")
    run(straight, 400, "strombom")
    assert state(world, [0, 2]) == state(straight, [0, 2])


def test_a_pickled_snapshot_restores_into_a_new_world():
    sc = scenario("rocks_early", "heading")
    seeds = [4, 9]
    straight = World(sc, seeds)
    run(straight, sc.max_steps, "strombom")
    world = World(sc, seeds)
    run(world, 200, "strombom")
    data = pickle.dumps(world.snapshot())
    assert b"pymunk" not in data  # plain arrays and the scenario, no engine objects
    fresh = World(sc, seeds)
    fresh.restore(pickle.loads(data))
    run(fresh, sc.max_steps, "strombom")
    assert state(fresh) == state(straight)
    assert [o.appear_at for o in fresh.obstacles][-1] == 150  # the dropped rock came along


def test_snapshots_are_independent_of_the_world_and_of_each_other():
    sc = scenario("debie2021")
    world = World(sc, [0, 1])
    run(world, 120, "strombom")
    snap = world.snapshot()
    twin = copy.deepcopy(snap)
    before = pickle.dumps(snap)
    run(world, 200, "strombom")
    assert pickle.dumps(snap) == before  # stepping the world does not touch it
    world.restore(twin)
    world.restore(snap)  # a snapshot can be restored more than once
    assert world.t == 120


def test_restoring_into_itself_at_random_times_changes_nothing():
    """Crowds the engine (a flock driven into the goal corner, noise off): restores of the
    current state, of one slot into another and into a new world, at random steps."""
    base = debie2021()
    sc = base.replace(n_sheep=40, max_steps=900)
    seeds = [7, 7, 7]
    straight = World(sc, seeds)
    run(straight, sc.max_steps, "strombom")
    world = World(sc, seeds)
    rng = np.random.default_rng(0)
    touched = 0
    while not world.done:
        run(world, world.t + int(rng.integers(1, 40)), "strombom")
        snap = world.snapshot()
        touched += sum(len(e.arbiters) for e in snap.engines)
        choice = rng.integers(0, 3)
        if choice == 0:
            world.restore(snap)
        elif choice == 1:
            world.restore(world.snapshot([0]), into=[int(rng.integers(1, 3))])
        else:
            fresh = World(sc, seeds)
            fresh.restore(snap)
            world = fresh
    assert touched > 0, "no contact was ever cached: the test did not exercise the arbiters"
    assert state(world) == state(straight)


def test_restore_into_restarted_slots():
    sc = scenario("debie2021").replace(actuation_noise=0.2)
    world = World(sc, [1, 2])
    run(world, 150, "strombom")
    snap = world.snapshot([0])
    world.restart_episodes([1], [99])  # a brand-new space in slot 1
    run(world, 160, "strombom")
    world.restore(snap, into=[1])
    twin = World(sc, [1])
    run(twin, 150, "strombom")
    twin.observe()
    run(world, 260, "strombom")
    run(twin, 250, "strombom")
    assert state(world, [1]) == state(twin, [0])


def fingerprint(world: World) -> bytes:
    return pickle.dumps((world.t, world.seeds, state(world), world.obstacles, world.scenario))


def test_bad_input_is_refused_in_one_line_and_changes_nothing():
    sc = scenario("debie2021")
    world = World(sc, [0, 1, 2])
    run(world, 50, "strombom")
    snap = world.snapshot([1])
    whole = world.snapshot()
    run(world, 60, "strombom")
    other = World(sc.replace(n_sheep=10), [0])
    noisy = World(sc, [0, 1, 2])
    noisy.set_noise(actuation=0.9)
    walled = World(sc, [0, 1, 2])
    walled.add_obstacle(CircleObstacle(center=(300.0, 300.0), radius=10.0))
    before = fingerprint(world)
    cases = [
        (lambda: world.restore("snapshot"), TypeError, "expected a WorldSnapshot"),
        (lambda: world.restore(snap, into=[3]), ValueError, "expected slots 0..2"),
        (lambda: world.restore(snap, into=[0, 0]), ValueError, "listed twice"),
        (lambda: world.restore(snap, into=[]), ValueError, "at least one"),
        (lambda: world.restore(snap, into=1), ValueError, "a list of episode slots"),
        (lambda: world.restore(whole, into=[0, 1]), ValueError, "2 slots for a snapshot of 3"),
        (lambda: world.snapshot([0, 7]), ValueError, "expected slots 0..2"),
        (lambda: world.snapshot([True]), ValueError, "whole numbers"),
        (lambda: other.restore(snap, into=[0]), ValueError, "20 sheep and 1 dogs, the world 10"),
        (lambda: noisy.restore(snap), ValueError, "noise levels"),
        (lambda: walled.restore(snap), ValueError, "obstacles"),
    ]
    for call, error, words in cases:
        with pytest.raises(error, match=words) as info:
            call()
        assert "\n" not in str(info.value)
    assert fingerprint(world) == before
    walled.restore(whole)  # into every slot the world's obstacles come back too
    assert walled.obstacles == list(whole.obstacles)


def test_every_per_episode_array_of_the_world_is_captured_or_scratch():
    world = World(scenario("debie2021"), [0, 1, 2])
    per_episode = {
        name
        for name, value in vars(world).items()
        if isinstance(value, np.ndarray) and value.ndim and value.shape[0] == 3
    }
    known = set(EPISODE_ARRAYS) | set(SCRATCH_ARRAYS) | set(LOCAL_ARRAYS)
    assert per_episode <= known, per_episode - known


def test_a_snapshot_is_plain_data():
    world = World(scenario("wall_gap"), [0])
    run(world, 30, "strombom")
    snap = world.snapshot()
    assert isinstance(snap, WorldSnapshot) and len(snap) == 1
    for engine in snap.engines:
        assert all(isinstance(a, np.ndarray) and a.dtype == np.int64 for a in engine.arrays())
    assert all(isinstance(a, np.ndarray) for a in snap.arrays.values())


def test_the_benchmark_measures_snapshot_and_restore_beside_an_env_step():
    from shepherd2d.cli.bench import format_report
    from shepherd2d.cli.bench.snapshots import snapshot_costs

    report = snapshot_costs(debie2021(), 5, 1, warm_up=50)
    assert report["supported"] and report["episodes"] == 20 and report["at_step"] == 50
    assert report["snapshot_us"] > 0 and report["restore_us"] > 0 and report["env_step_us"] > 0
    assert report["snapshot_plus_restore_in_env_steps"] > 0
    # The line, from hand-made figures: (30 + 20) us over the cheaper 10 us env-step = 5.
    made = {
        "supported": True,
        "at_step": 50,
        "episodes": 20,
        "cached_contacts": 7,
        "snapshot_us": 30.0,
        "restore_us": 20.0,
        "env_step_start_us": 12.5,
        "env_step_here_us": 10.0,
        "env_step_us": 10.0,
        "snapshot_plus_restore_in_env_steps": 5.0,
    }
    assert format_report({"snapshots": made}) == (
        "exact snapshot + restore of one N = 20 episode (step 50 of 20 batched, 7 contacts "
        "cached): snapshot 30.0 us + restore 20.0 us = 5.0 batched env-steps (the cheaper of "
        "12.5 us from the start and 10.0 us from there)"
    )
    off = format_report({"snapshots": {"supported": False, "reason": "pymunk 9 not verified"}})
    assert off == "exact snapshots: not available (pymunk 9 not verified)"


def test_a_restore_into_some_slots_at_a_drop_step_needs_the_perception_drawn():
    sc = scenario("rocks_early")
    world = World(sc, [0, 1])
    run(world, 150, "random")  # the rock is due at step 150
    snap, whole = world.snapshot([0]), world.snapshot()
    with pytest.raises(ValueError, match="drops at this step"):
        world.restore(snap, into=[1])
    world.observe()
    with pytest.raises(ValueError, match="drops at this step"):
        world.restore(snap, into=[1])  # the snapshot's perception was not drawn
    world.restore(world.snapshot([0]), into=[1])
    world.restore(whole)  # into every slot: nothing to draw
    run(world, 200, "random")
    assert len(world.obstacles) == len(sc.obstacles)


def test_the_packed_rows_are_the_world_arrays_even_after_one_is_rebound():
    world = World(scenario("wall_gap"), [0, 1, 2])
    run(world, 40, "strombom")
    snap = world.snapshot([2, 0])
    for name, array in snap.arrays.items():
        assert array.dtype == getattr(world, name).dtype
        assert np.array_equal(array, getattr(world, name)[[2, 0]], equal_nan=True), name
    world.heading = world.heading.copy()  # a rebound attribute: a new packing, no stale views
    world.heading[1] = (1.0, 0.0)
    assert np.array_equal(world.snapshot([1]).arrays["heading"][0, 0], (1.0, 0.0))
    world.restore(snap, into=[1, 2])
    assert np.array_equal(world.heading[1], snap.arrays["heading"][0])
    world.heading = np.asfortranarray(world.heading)  # not C-contiguous: refused in one line
    assert not world.heading.flags.c_contiguous
    with pytest.raises(ValueError, match=r"^snapshot: world.heading is not C-contiguous$"):
        world.snapshot([0])
