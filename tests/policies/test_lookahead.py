"""The lookahead oracle: its name, its branches and score, and that it only reads the world."""

from __future__ import annotations

import dataclasses
import json
import pickle

import numpy as np
import pymunk
import pytest

from policies import LookaheadPolicy, PolicyError, StrombomPolicy, get_policy, policy_cost
from policies.lookahead import (
    DEFAULT_EVERY,
    DEFAULT_HORIZON,
    parse_lookahead,
    strombom_behaviour,
)
from shepherd2d._engine import support
from shepherd2d.cli import main
from shepherd2d.observation import COLLECT, DRIVE, REST, Decision
from shepherd2d.runner import bind_policy, run_episodes, run_world
from shepherd2d.scenario import debie2021, load_scenario
from shepherd2d.snapshot import EPISODE_ARRAYS, snapshot_support
from shepherd2d.world import World

SUPPORT = snapshot_support()
# Skipped only on a pymunk release nobody verified snapshots on; on a verified one (the
# pinned release) a refusal fails every test here instead of hiding the broken feature.
pytestmark = pytest.mark.skipif(
    not SUPPORT[0] and pymunk.version not in support.verified("snapshots"), reason=SUPPORT[1]
)


def small(steps: int = 80, noise: float = 0.5, dogs: int = 1, near: bool = True):
    """10 sheep, noisy; ``near``: spawned beside the goal, so a branch can pen them."""
    sc = debie2021().replace(
        n_sheep=10, max_steps=steps, actuation_noise=noise, perception_noise=0.3
    )
    if near:
        sc = sc.replace(spawn=((20.0, 20.0), (40.0, 40.0)), dog_start=((70.0, 70.0),))
    return sc.with_dogs(dogs) if dogs > 1 else sc


# ---------------------------------------------------------------------- the name


def test_names_and_defaults():
    plain = get_policy("lookahead")
    assert isinstance(plain, LookaheadPolicy)
    assert (plain.horizon, plain.every) == (DEFAULT_HORIZON, DEFAULT_EVERY)
    assert plain.name == f"lookahead:horizon={DEFAULT_HORIZON},every={DEFAULT_EVERY}"
    p = get_policy("lookahead:horizon=50,every=5")
    assert (p.horizon, p.every, p.name) == (50, 5, "lookahead:horizon=50,every=5")
    assert get_policy("lookahead:every=7").horizon == DEFAULT_HORIZON
    assert get_policy("lookahead:horizon=8").every == 8  # the default, capped at horizon
    assert get_policy("lookahead:horizon=5000,every=5000").every == 5000


@pytest.mark.parametrize(
    "name, words",
    [
        ("lookahead:depth=3", ["unknown option 'depth'", "horizon, every"]),
        ("lookahead:horizon=abc", ["horizon", "whole number", "'abc'"]),
        ("lookahead:horizon=2.5", ["horizon", "whole number"]),
        ("lookahead:horizon=-3", ["horizon", "whole number"]),
        ("lookahead:horizon=0", ["horizon", "1..5000", "0"]),
        ("lookahead:horizon=5001", ["horizon", "1..5000"]),
        ("lookahead:every=0", ["every", "1..horizon"]),
        ("lookahead:horizon=10,every=11", ["every", "1..horizon (10)", "11"]),
        ("lookahead:horizon=10,horizon=20", ["'horizon' given twice"]),
        ("lookahead:", ["OPTION=VALUE"]),
        ("lookahead:horizon", ["OPTION=VALUE"]),
    ],
)
def test_bad_names_are_one_line_naming_the_option(name, words):
    with pytest.raises(PolicyError) as err:
        get_policy(name)
    message = str(err.value)
    assert "\n" not in message and name in message
    for word in words:
        assert word in message


def test_cli_refuses_a_bad_option_in_one_line(capsys):
    assert main(["episode", "--policy", "lookahead:every=x", "--max-steps", "5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "every" in err and "Traceback" not in err


def test_help_says_it_is_not_deployable(capsys):
    assert main(["episode", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "lookahead[:horizon=H,every=E]" in text and "not a deployable dog" in text


def test_unbound_or_wrong_world_is_refused():
    policy = LookaheadPolicy(horizon=5, every=5)
    world = World(small(), [1])
    with pytest.raises(RuntimeError, match="bind"):
        policy(world.observe())
    other = World(small(), [2])
    bind_policy(policy, other)
    with pytest.raises(RuntimeError, match="bind"):
        policy(world.observe())


def test_bind_policy_leaves_other_policies_alone():
    policy = StrombomPolicy()
    before = dict(policy.__dict__)
    bind_policy(policy, World(small(), [1]))
    assert policy.__dict__ == before


def test_pickles_unbound():
    policy = LookaheadPolicy(horizon=6, every=3)
    bind_policy(policy, World(small(), [1]))
    again = pickle.loads(pickle.dumps(policy))
    assert again.name == policy.name and again._world is None and again._scratch is None


# ---------------------------------------------------------------------- the branches


def branch_by_hand(live: World, e: int, b: int, horizon: int, every: int, dog: int = 0):
    """One branch of episode ``e`` in a world of its own (not the policy's batch):
    ``dog`` does behaviour ``b`` for ``every`` steps, Strombom's rule otherwise; its score."""
    w = World(live.scenario, [live.seeds[e]])
    w.restore(live.snapshot([e]), into=[0])
    for h in range(horizon):
        if w.done:
            break
        o = w.observe()
        beh = strombom_behaviour(o)
        if h < every:
            beh[:, dog] = b
        w.step(Decision(behaviour=beh, collect_index=o.furthest))
    if w.success[0]:
        return (0.0, float(w.steps[0]))
    flock = w.sheep[0]
    gcm = flock.mean(axis=0)
    route = float(np.linalg.norm(gcm - np.asarray(w.scenario.goal)))
    far = float(np.linalg.norm(flock - gcm, axis=1).max())
    return (1.0, route + max(0.0, far - w.scenario.f_n))


def test_picks_the_branch_that_scores_best_by_hand():
    # Flocks beside the goal: every branch pens them within the horizon, at different
    # steps; the policy's batched branches match ones run apart, world by world.
    horizon, every = 40, 10
    live = World(small(steps=200), [3, 4, 5, 6])
    policy = LookaheadPolicy(horizon=horizon, every=every)
    bind_policy(policy, live)
    for _ in range(5):  # some way in, so the branches start from a moving state
        live.step(StrombomPolicy()(live.observe()))
    obs = live.observe()
    scores = policy.branch_scores(obs)
    plan = policy.decide(obs)
    distinct = 0
    for e in range(live.n_episodes):
        mine = [branch_by_hand(live, e, b, horizon, every) for b in (DRIVE, COLLECT, REST)]
        assert [tuple(s) for s in scores[e, 0]] == mine
        assert all(s[0] == 0.0 for s in mine)  # all pen the flock: the step decides
        best = min(range(3), key=lambda b, mine=mine: mine[b])  # ties: the lower code
        assert plan[e, 0] == best
        distinct += sorted(mine)[0] < sorted(mine)[1]  # one branch strictly best
    assert distinct  # a real choice somewhere
    # Far from the goal nothing pens within 40 steps: the distance term decides.
    far = World(small(steps=200, near=False), [3])
    bind_policy(policy, far)
    scores = policy.branch_scores(far.observe())
    mine = [branch_by_hand(far, 0, b, horizon, every) for b in (DRIVE, COLLECT, REST)]
    assert [tuple(s) for s in scores[0, 0]] == mine and all(s[0] == 1.0 for s in mine)


def test_the_chosen_branch_is_the_live_future_common_random_numbers():
    # horizon == every: each branch holds its behaviour the whole horizon, so the chosen
    # one is exactly what the live episode then does -- streams included.
    live = World(small(steps=300, near=False), [7])
    policy = LookaheadPolicy(horizon=15, every=15)
    bind_policy(policy, live)
    start = live.rng.copy()
    decision = policy(live.observe())
    scratch = policy._scratch
    chosen = int(decision.behaviour[0, 0])
    for _ in range(15):
        live.step(policy(live.observe()))
    assert np.array_equal(scratch.pos[chosen], live.pos[0])
    assert np.array_equal(scratch.heading[chosen], live.heading[0])
    assert scratch.rng[chosen] == live.rng[0]
    # All three branches started from the live stream; the kernels draw a count that
    # depends on what the bodies do (a resting dog draws no heading noise), so after
    # the horizon the streams of different behaviours have moved on by different counts.
    assert not np.array_equal(live.rng, start)
    assert len({int(scratch.rng[b]) for b in range(3)}) > 1


def test_the_live_world_is_only_read():
    live = World(small(steps=300, near=False), [11, 12])
    policy = LookaheadPolicy(horizon=30, every=10)
    bind_policy(policy, live)
    for _ in range(12):
        live.step(StrombomPolicy()(live.observe()))
    obs = live.observe()
    before = {name: getattr(live, name).copy() for name in EPISODE_ARRAYS}
    t, seeds = live.t, list(live.seeds)
    policy.decide(obs)
    assert live.t == t and live.seeds == seeds and live.observe() is obs
    for name, array in before.items():
        assert np.array_equal(getattr(live, name), array), name


class Replay:
    """The behaviours a lookahead run took, step by step, without any lookahead."""

    name = "replay"

    def __init__(self, behaviour: np.ndarray) -> None:
        self.behaviour = behaviour
        self.t = 0

    def __call__(self, obs):
        beh = self.behaviour[min(self.t, len(self.behaviour) - 1)].reshape(1, -1)
        self.t += 1
        return Decision(behaviour=beh.astype(np.int64), collect_index=obs.furthest)


@pytest.mark.parametrize("noise, dogs", [(0.5, 1), (1.0, 2)])
def test_an_episode_equals_replaying_its_behaviours(noise, dogs):
    sc = small(steps=120, noise=noise, dogs=dogs, near=False)
    world = World(sc, [21])
    trace = run_world(world, LookaheadPolicy(horizon=20, every=5), trace_episode=0)
    again = World(sc, [21])
    replayed = run_world(again, Replay(trace.behaviour), trace_episode=0)
    assert np.array_equal(trace.sheep, replayed.sheep)
    assert np.array_equal(trace.dog, replayed.dog)
    assert world.metrics() == again.metrics()
    strombom, _ = run_episodes(sc, StrombomPolicy(), [21], trace=True)
    assert world.metrics() != strombom  # the oracle did decide something else


def test_seeded_runs_repeat_and_the_scratch_world_is_reused():
    sc = small(steps=60, near=False)
    policy = LookaheadPolicy(horizon=12, every=6)
    first, _ = run_episodes(sc, policy, [5, 6])
    scratch = policy._scratch
    second, _ = run_episodes(sc, policy, [5, 6])
    assert policy._scratch is scratch  # same scenario and batch: built once
    assert first == second
    # 60 steps, a decision every 6; the last branches stop at the budget
    assert policy.decisions == 10 and 9 * 12 < policy.scratch_steps < 10 * 12
    fresh, _ = run_episodes(sc, LookaheadPolicy(horizon=12, every=6), [5, 6])
    assert fresh == first
    assert run_episodes(sc, policy, [6])[0] == first[1:]  # an episode is its own, batch aside


def test_several_dogs_are_decided_per_dog():
    # each dog's branches vary its own behaviour, the other dog following Strombom
    horizon, every = 30, 10
    live = World(small(steps=200, dogs=2), [8])
    policy = LookaheadPolicy(horizon=horizon, every=every)
    bind_policy(policy, live)
    obs = live.observe()
    scores = policy.branch_scores(obs)
    assert scores.shape == (1, 2, 3, 2)
    assert policy._scratch.n_episodes == 6  # 3 behaviours x 2 dogs x 1 episode
    for dog in range(2):
        mine = [branch_by_hand(live, 0, b, horizon, every, dog) for b in range(3)]
        assert [tuple(s) for s in scores[0, dog]] == mine


def test_obstacles_dropping_later_are_followed():
    # rocks: a rock drops at step 10; the scratch world follows the live one's drops
    sc = load_scenario("rocks").replace(max_steps=40, n_sheep=10)
    assert any(o.appear_at for o in sc.obstacles)
    obstacles = tuple(
        dataclasses.replace(o, appear_at=10) if o.appear_at else o for o in sc.obstacles
    )
    sc = sc.replace(obstacles=obstacles)
    world = World(sc, [2])
    trace = run_world(world, LookaheadPolicy(horizon=20, every=8), trace_episode=0)
    again = World(sc, [2])
    assert run_world(again, Replay(trace.behaviour), trace_episode=0).sheep.tobytes() == (
        trace.sheep.tobytes()
    )


# ---------------------------------------------------------------------- the command line


def test_episode_cli_runs_it(capsys):
    args = ["episode", "--policy", "lookahead:horizon=10,every=5", "--sheep", "10"]
    args += ["--max-steps", "30", "--episodes", "2", "--seed", "3", "--json", "--no-progress"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["policy"] == "lookahead:horizon=10,every=5"
    assert [e["steps"] for e in out["episodes"]] == [30, 30]
    sc = debie2021().replace(n_sheep=10, max_steps=30)
    expected, _ = run_episodes(sc, get_policy("lookahead:horizon=10,every=5"), [3, 4])
    assert out["episodes"] == [m.to_dict() for m in expected]


@pytest.mark.slow
def test_teams_and_render_run_it(tmp_path, capsys):
    args = ["teams", "--policies", "strombom,lookahead:horizon=10,every=10", "--team-sizes"]
    args += ["1,2", "--flock-sizes", "10", "--episodes", "2", "--max-steps", "40", "--json"]
    args += ["--no-progress"]
    assert main(args) == 0
    out = tmp_path / "a.gif"
    args = ["render", "--policy", "lookahead:horizon=10,every=10", "--sheep", "10"]
    args += ["--max-steps", "30", "--out", str(out), "--every", "10", "--size", "64x64"]
    assert main(args) == 0 and out.exists()


def test_policy_lists_keep_a_policys_options_together():
    from shepherd2d.cli.common import split_policy_names

    assert split_policy_names("strombom,lookahead:horizon=50,every=5,cadsheep") == [
        "strombom",
        "lookahead:horizon=50,every=5",
        "cadsheep",
    ]
    assert split_policy_names("lookahead,strombom") == ["lookahead", "strombom"]
    assert split_policy_names("a,b=1") == ["a", "b=1"]  # no options before: a name of its own


def test_the_benchmark_measures_it_beside_a_plain_env_step():
    from shepherd2d.cli.bench import format_report
    from shepherd2d.cli.bench.lookahead import lookahead_costs

    report = lookahead_costs(debie2021(), 7, 1, "lookahead:horizon=10,every=5")
    assert report["supported"] and report["steps"] == 10  # whole decisions: 2 of 5 steps
    assert report["scratch_steps_per_decision"] == 10
    ratio = report["lookahead_us"] / report["strombom_us"]
    assert report["lookahead_in_env_steps"] == pytest.approx(ratio)
    assert ratio > 1  # 3 branches x 10 steps every 5 steps cost more than one step
    line = format_report({"lookahead": report})
    assert line.startswith("lookahead oracle (lookahead:horizon=10,every=5; reads the true")
    assert "not a deployable dog" in line and "batched env-steps under Strombom" in line


def test_the_studys_evaluation_of_a_policy_name_runs_it():
    from evolve.core.config import SweepConfig
    from evolve.study.sweep import _eval_job, execute_job

    name = "lookahead:horizon=10,every=5"
    sc = debie2021().replace(n_sheep=10, max_steps=30)
    cfg = SweepConfig(scenario=sc, eval_episodes=2, policies=("strombom", name))
    job = _eval_job(cfg, name, 0.5, None, None)
    got = execute_job(job)["episodes"]
    seeds = [e["seed"] for e in got]
    expected, _ = run_episodes(cfg.scenario_at(0.5), get_policy(name), seeds)
    assert [e["steps"] for e in got] == [m.steps for m in expected]
    assert [e["final_gcm_goal"] for e in got] == [m.final_gcm_goal for m in expected]


@pytest.mark.parametrize("text", ["9" * 5000, "0" * 30 + "7", "123456789"])
def test_an_option_of_any_length_is_one_line(text):
    if text.lstrip("0") == "7":  # leading zeros are still the number seven
        assert parse_lookahead(f"lookahead:horizon={text}").horizon == 7
        return
    with pytest.raises(PolicyError, match=r"horizon: expected 1\.\.5000") as caught:
        parse_lookahead(f"lookahead:horizon={text}")
    assert len(str(caught.value)) < 200


def test_its_cost_is_known_before_it_is_bound_and_a_too_large_scratch_is_refused():
    policy = LookaheadPolicy(horizon=20, every=5)
    assert policy_cost(policy, 100, 64) == (3 * 64 * 100, 3 * 64 * 20 / 5)
    assert policy_cost(StrombomPolicy(), 100, 64) == (0, 0.0)
    world = World(debie2021().with_dogs(64).replace(max_steps=10), list(range(100)))
    with pytest.raises(PolicyError, match=r"its scratch world .* more than the"):
        bind_policy(policy, world)


def test_a_plan_is_made_again_after_its_world_is_restored():
    live = World(small(steps=200), [3])
    policy = LookaheadPolicy(horizon=30, every=10)
    bind_policy(policy, live)
    early = live.snapshot()
    for _ in range(4):
        live.step(policy(live.observe()))
    made = policy.decisions
    live.restore(early)  # back to step 0: the plan of step 0..9 is stale
    policy(live.observe())
    assert policy.decisions == made + 1
    policy(live.observe())  # the same step again: no new plan
    assert policy.decisions == made + 1
