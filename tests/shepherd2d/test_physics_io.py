"""The ways through the physics stage: the choice between them and their equality.

On the fast path a world steps all its spaces in one compiled call
(``physics.advance_spaces``, switch ``physics.COMPILED``); the Python loop over
``SpaceIO.advance`` makes the same C calls and must give the same bits, and so must the
public ``pymunk.batch`` API.

The fast path calls pymunk's private cffi structs, so it runs only on the releases in
``physics.VERIFIED_PYMUNK``; every other release gets the public ``pymunk.batch`` API.
``test_fast_path_matches_the_fallback_bit_for_bit`` is also how a release is verified:
install it to a directory, put that directory first on ``PYTHONPATH``, run this file
(the fast run is forced whatever the version) and, if it passes, add the version to
``VERIFIED_PYMUNK``.
"""

from __future__ import annotations

import numpy as np
import pymunk
import pytest

from policies import StrombomPolicy
from shepherd2d import physics
from shepherd2d.metrics import EpisodeMetrics
from shepherd2d.runner import run_world
from shepherd2d.scenario import Scenario, debie2021, load_scenario
from shepherd2d.world import World

STEPS = 600  # the flocks first touch after ~430 steps
SEEDS = [0, 1, 2, 3]
CONTACT_SCENARIOS = pytest.mark.parametrize(
    "scenario",
    [
        debie2021().replace(actuation_noise=1.0, perception_noise=1.0),
        load_scenario("wall_gap").replace(actuation_noise=0.5),
        load_scenario("rocks").replace(actuation_noise=0.4),
    ],
    ids=["debie2021-noise1", "wall_gap", "rocks"],
)
"""Noisy runs in which bodies touch: the open paddock, a wall with a gap, rocks that drop."""


def test_fast_path_only_on_verified_versions_with_the_internals():
    for version in physics.VERIFIED_PYMUNK:
        allowed, reason = physics.fast_path_allowed(version, True)
        assert allowed and version in reason
        allowed, reason = physics.fast_path_allowed(version, False)
        assert not allowed and "internals" in reason
    newest = physics.VERIFIED_PYMUNK[-1]
    major = int(newest.split(".")[0])
    # Next major, a pre-release and a local build of a verified one, a shortened string.
    for version in (f"{major + 1}.0.0", f"{newest}rc1", f"{newest}+local", newest[:3]):
        assert version not in physics.VERIFIED_PYMUNK
        allowed, reason = physics.fast_path_allowed(version, True)
        assert not allowed and "not verified" in reason and version in reason


def test_start_up_choice_follows_the_installed_version(monkeypatch):
    # The pinned release is verified and has the internals: the fast path, said so.
    if pymunk.version in ("7.1.0", "7.2.0", "7.3.1", "7.4.0") and physics.FAST_AVAILABLE:
        assert physics.FAST and f"pymunk {pymunk.version} verified" == physics.FAST_REASON
        assert physics.io_path() == f"fast (pymunk {pymunk.version} verified)"
    monkeypatch.setattr(physics, "FAST", False)  # switched off by hand: the public API, said so
    assert physics.io_path() == "public API (FAST switched off)"
    _unverified(monkeypatch)
    assert physics.io_path() == (
        f"public API (pymunk {pymunk.version} is not verified for the fast physics I/O path; "
        "verified: 7.1.0, 7.2.0, 7.3.1, 7.4.0)"
    )


def _unverified(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make the running pymunk look like a release nobody verified, and redo the choice."""
    monkeypatch.setattr(pymunk, "version", f"{pymunk.version}+unverified")
    fast, reason = physics.decide_path()
    monkeypatch.setattr(physics, "FAST", fast)
    monkeypatch.setattr(physics, "FAST_REASON", reason)


def test_unverified_version_falls_back_without_error(monkeypatch):
    _unverified(monkeypatch)
    assert not physics.FAST and physics.io_path().startswith("public API (")
    assert "not verified" in physics.io_path()
    world = World(debie2021().replace(max_steps=5), [0, 1])
    assert not any(io.fast for io in world._io)
    run_world(world, StrombomPolicy())
    assert world.t == 5 and np.all(np.isfinite(world.pos))


def _run(scenario: Scenario) -> tuple[list[bool], np.ndarray, list[EpisodeMetrics], bool]:
    """Each space's path, every step's positions of all episodes, the metrics, and
    whether any step had bodies touching (the contact trial ran)."""
    world = World(scenario.replace(max_steps=STEPS), SEEDS)
    frames, touching = [world.pos.copy()], []

    def record(w: World) -> None:
        frames.append(w.pos.copy())
        touching.append(bool(w._trial.any()))

    run_world(world, StrombomPolicy(), on_step=record)
    return [io.fast for io in world._io], np.stack(frames), world.metrics(), any(touching)


@CONTACT_SCENARIOS
def test_fast_path_matches_the_fallback_bit_for_bit(monkeypatch, scenario):
    if not physics.FAST_AVAILABLE:
        pytest.skip(f"pymunk {pymunk.version} lacks the fast path's internals")
    monkeypatch.setattr(physics, "FAST", True)  # forced, so that a new release can be checked
    fast_paths, fast_pos, fast_metrics, fast_touching = _run(scenario)
    _unverified(monkeypatch)
    public_paths, public_pos, public_metrics, public_touching = _run(scenario)
    assert all(fast_paths) and not any(public_paths)
    assert fast_touching and public_touching  # contacts were solved, not just free flight
    assert fast_pos.shape == public_pos.shape and np.array_equal(fast_pos, public_pos)
    assert fast_metrics == public_metrics


def _stepped(scenario: Scenario, compiled: bool) -> tuple[bool, np.ndarray, list[EpisodeMetrics]]:
    """A world of four episodes run with the compiled step on or off: 250 steps, then
    episode 1 restarted on a new seed (where the scenario drops no obstacle later) and
    slot 2 branched from a snapshot of slot 0, then on to the end.  Whether it used the
    compiled step, every step's positions, the metrics."""
    physics.COMPILED = compiled
    world = World(scenario.replace(max_steps=STEPS), SEEDS)
    used = world._compiled_io
    policy, frames = StrombomPolicy(), [world.pos.copy()]
    for t in range(STEPS):
        if t == 250:
            if not any(o.appear_at > 0 for o in scenario.obstacles):  # else refused
                world.restart_episodes([1], [99])
            world.restore(world.snapshot([0]), into=[2])
            used = used and world._compiled_io
        world.step(policy(world.observe()))
        frames.append(world.pos.copy())
    return used, np.stack(frames), world.metrics()


@CONTACT_SCENARIOS
def test_compiled_step_matches_the_python_loop_bit_for_bit(monkeypatch, scenario):
    if not physics.FAST:
        pytest.skip(physics.FAST_REASON)
    monkeypatch.setattr(physics, "COMPILED", True)
    used, compiled_pos, compiled_metrics = _stepped(scenario, True)
    unused, loop_pos, loop_metrics = _stepped(scenario, False)
    assert used and not unused
    assert np.array_equal(compiled_pos, loop_pos)
    assert compiled_metrics == loop_metrics


def test_a_space_off_the_fast_path_sends_the_world_back_to_the_loop(monkeypatch):
    if not physics.FAST:
        pytest.skip(physics.FAST_REASON)
    monkeypatch.setattr(physics, "COMPILED", True)
    scenario = debie2021().replace(actuation_noise=0.8, max_steps=STEPS)
    runs = []
    for mixed in (True, False):
        monkeypatch.setattr(physics, "FAST", True)
        world, policy = World(scenario, SEEDS), StrombomPolicy()
        assert world._compiled_io
        for t in range(STEPS):
            if t == 100:
                monkeypatch.setattr(physics, "FAST", not mixed)
                world.restart_episodes([3], [7])  # a new space, on the public path if mixed
                assert world._compiled_io is not mixed
            world.step(policy(world.observe()))
        assert [io.fast for io in world._io] == [True, True, True, not mixed]
        runs.append((world.pos.copy(), world.metrics()))
    assert np.array_equal(runs[0][0], runs[1][0]) and runs[0][1] == runs[1][1]


def test_io_benchmark_compares_both_paths_and_restores_the_switch(monkeypatch):
    from shepherd2d.cli.bench import compare_io_paths, format_io_report

    if not physics.FAST:
        pytest.skip(physics.FAST_REASON)
    report = compare_io_paths(episodes=2, steps=20, repeats=1)
    assert physics.FAST  # the benchmark's flips are undone
    assert physics.COMPILED
    rates = ("compiled", "fast", "public")
    assert all(report[f"{path}_env_steps_per_s"] > 0 for path in rates)
    assert (
        report["compiled_ratio"]
        == report["compiled_env_steps_per_s"] / report["fast_env_steps_per_s"]
    )
    text = format_io_report(report)
    assert "fast / public" in text and "compiled / Python loop" in text
    _unverified(monkeypatch)  # no fast path: nothing to time, and the report says why
    report = compare_io_paths(episodes=2, steps=20, repeats=1)
    assert "ratio" not in report and "not verified" in format_io_report(report)
