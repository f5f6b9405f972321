"""The kinematic bound of an episode's start and herding efficiency (issue 20, item 3).

``bound_steps`` = ceil(max over sheep i outside the goal region of (d_route(i, goal) -
goal_radius) / delta + max(0, min_j |dog_j - i| - r_s) / delta_s), 0 when every sheep starts
in the goal region (docs/MODEL.md, "Kinematic bound and herding efficiency"); efficiency =
median over episodes of bound_steps / steps, a failure counted at the budget.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from evolve.core.config import SweepConfig
from evolve.study.jobs import Job
from evolve.study.summary import summarise_rows
from evolve.study.sweep import result_rows
from policies import StrombomPolicy
from shepherd2d.cli import main
from shepherd2d.metrics import EpisodeMetrics, efficiency, episode_efficiency, summarise
from shepherd2d.runner import run_world, start_bound_steps
from shepherd2d.scenario import debie2021, load_scenario
from shepherd2d.world import World


def placed(scenario, sheep, dogs, seed: int = 0) -> World:
    """A one-episode world with its bodies put where the test says, before any step."""
    world = World(scenario, [seed])
    world.set_state(0, sheep=np.asarray(sheep, float), dogs=np.asarray(dogs, float))
    return world


# ---------------------------------------------------------------------- the bound


def test_bound_of_a_hand_placed_start():
    sc = debie2021().replace(n_sheep=2)
    # Sheep 0 is the farther: 500 m from the goal (0, 0), 470 m beyond its 30 m radius, at
    # delta = 1 m a step.  The dog is 215 m from it: 150 m to come within r_s = 65 m, at
    # delta_s = 1.5 m a step.  470 + 150 / 1.5 = 570.
    world = placed(sc, [[300.0, 400.0], [60.0, 80.0]], [[300.0, 185.0]])
    assert world.bound_steps.tolist() == [570]
    assert world.metrics()[0].bound_steps == 570
    # The speeds are the model's: delta = 2 halves the sheep's part (235 + 100).
    fast = sc.replace(model=dataclasses.replace(sc.model, delta=2.0))
    assert placed(fast, [[300.0, 400.0], [60.0, 80.0]], [[300.0, 185.0]]).bound_steps[0] == 335
    # A dog already within r_s of that sheep adds nothing; a part-step rounds up.
    assert placed(sc, [[300.0, 400.0], [60.0, 80.0]], [[300.0, 350.0]]).bound_steps[0] == 470
    assert placed(sc, [[300.0, 400.5], [60.0, 80.0]], [[300.0, 350.0]]).bound_steps[0] == 471


def test_the_sheep_that_waits_longest_for_a_dog_sets_the_bound():
    sc = debie2021().replace(n_sheep=2)
    # The farthest sheep, 500 m from the goal (470 m to go), has the dog 40 m off, within
    # r_s; the other, 483.7 m from the goal (453.7 m to go), waits for the dog to come
    # 400 - 65 = 335 m (223.3 steps): 677.1 steps, more than the farthest sheep's 470.
    world = placed(sc, [[480.0, 140.0], [240.0, 420.0]], [[480.0, 100.0]])
    assert world.bound_steps[0] == math.ceil(math.hypot(240, 420) - 30 + 335 / 1.5) == 678


def test_the_nearest_dog_counts():
    sc = debie2021().replace(n_sheep=2, n_dogs=2, dog_start=((0.0, 0.0), (4.0, 0.0)))
    # Dog 1 is 65 + 30 m from the farthest sheep, dog 0 much farther: 470 + 30 / 1.5.
    world = placed(sc, [[300.0, 400.0], [60.0, 80.0]], [[10.0, 10.0], [300.0, 305.0]])
    assert world.bound_steps[0] == 490


def test_zero_when_every_sheep_starts_in_the_goal():
    sc = debie2021().replace(n_sheep=3)
    world = placed(sc, [[5.0, 5.0], [10.0, 20.0], [20.0, 20.0]], [[400.0, 400.0]])
    assert world.bound_steps[0] == 0
    metrics = world.metrics()[0]
    assert metrics.bound_steps == 0 and episode_efficiency(metrics) == 0.0


def test_with_obstacles_the_bound_goes_along_the_route():
    walled = load_scenario("wall_gap")
    open_ground = walled.replace(obstacles=())
    # Behind the wall at x 0..220, y 100..110: straight 302.6 m to the goal, along the
    # route through the gap at x 220..280 much farther.
    sheep, dog = [[40.0, 300.0]] + [[20.0 + i, 200.0] for i in range(19)], [[60.0, 300.0]]
    straight = placed(open_ground, sheep, dog)
    route = placed(walled, sheep, dog)
    assert straight.bound_steps[0] == math.ceil(math.hypot(40.0, 300.0) - 30.0)
    d = max(route.route_goal(x, y) for x, y in sheep)
    assert d > math.hypot(40.0, 300.0) + 100.0
    assert route.bound_steps[0] == math.ceil(d - 30.0 - 1e-9)
    assert route.bound_steps[0] > straight.bound_steps[0]
    # The spawned starts: the route never makes a bound smaller than the straight one.
    seeds = list(range(20))
    world = World(walled, seeds)
    plain = World(open_ground, seeds)
    for e in range(len(seeds)):
        plain.set_state(e, sheep=world.sheep[e], dogs=world.dogs[e])
    assert np.all(world.bound_steps >= plain.bound_steps)
    assert np.any(world.bound_steps > plain.bound_steps)


def test_the_bound_is_of_the_start_and_deterministic():
    sc = debie2021().replace(max_steps=40)
    seeds = [11, 12, 13]
    world = World(sc, seeds)
    start = world.bound_steps.copy()
    assert start.tolist() == World(sc, seeds).bound_steps.tolist()
    # An episode's bound does not depend on its batch.
    assert [World(sc, [s]).bound_steps[0] for s in seeds] == start.tolist()
    assert start_bound_steps(sc, seeds) == start.tolist()
    run_world(world, StrombomPolicy())
    assert world.bound_steps.tolist() == start.tolist()  # stepping does not change it
    assert [m.bound_steps for m in world.metrics()] == start.tolist()
    world.set_state(0, sheep=np.full((sc.n_sheep, 2), 250.0) + np.arange(sc.n_sheep)[:, None])
    assert world.bound_steps[0] == start[0]  # a running episode keeps its start's bound
    # A restarted episode gets the bound of its new start, as a new world would.
    world.restart_episodes([1], [99])
    assert world.bound_steps[1] == World(sc, [99]).bound_steps[0]
    assert world.bound_steps[[0, 2]].tolist() == start[[0, 2]].tolist()


def test_a_snapshot_carries_the_bound():
    sc = debie2021()
    world = World(sc, [1, 2])
    snap = world.snapshot([0])
    world.restore(snap, into=[1])
    assert world.bound_steps[1] == world.bound_steps[0] == World(sc, [1]).bound_steps[0]


# ---------------------------------------------------------------------- efficiency


def episode(bound: int | None, success: bool, steps: int) -> EpisodeMetrics:
    return EpisodeMetrics(
        seed=0,
        success=success,
        steps=steps,
        final_gcm_goal=0.0,
        mean_sheep_goal=0.0,
        mean_gcm_goal=0.0,
        drive=0,
        collect=0,
        rest=0,
        switches=0,
        dog_path=0.0,
        bound_steps=bound,
    )


def test_efficiency_is_the_median_with_failures_at_the_budget():
    # 40/50 = 0.8, 20/100 = 0.2, and the failure (stopped at 80 of a 200-step budget)
    # 60/200 = 0.3: median 0.3.  Counted at its own 80 steps it would be 0.75, the median 0.75.
    eps = [episode(40, True, 50), episode(20, True, 100), episode(60, False, 80)]
    assert efficiency(eps, max_steps=200) == pytest.approx(0.3)
    assert efficiency(eps) == pytest.approx(0.75)
    s = summarise(eps, max_steps=200)
    assert s["efficiency"] == pytest.approx(0.3) and s["median_bound_steps"] == 40.0
    # an even count: the mean of the middle two (0.2, 0.3, 0.5, 0.8)
    four = [*eps, episode(50, True, 100)]
    assert efficiency(four, max_steps=200) == pytest.approx(0.4)
    # an episode without a bound (a table older than the column): no figure
    assert efficiency([*eps, episode(None, True, 10)]) is None
    assert summarise([episode(None, True, 10)])["efficiency"] is None


# ---------------------------------------------------------------------- outputs


def test_episode_json_and_table_report_the_bound(capsys):
    args = ["episode", "--sheep", "8", "--seed", "5", "--episodes", "3", "--max-steps", "60"]
    assert main([*args, "--json", "--no-progress"]) == 0
    report = json.loads(capsys.readouterr().out)
    sc = debie2021().replace(n_sheep=8, max_steps=60)
    bounds = start_bound_steps(sc, [5, 6, 7])
    assert [e["bound_steps"] for e in report["episodes"]] == bounds
    assert list(report["episodes"][0])[-1] == "bound_steps"  # added last
    at = [e["steps"] if e["success"] else 60 for e in report["episodes"]]
    ratios = [b / s for b, s in zip(bounds, at, strict=True)]
    assert report["summary"]["efficiency"] == pytest.approx(float(np.median(ratios)))
    assert report["summary"]["median_bound_steps"] == float(np.median(bounds))
    assert main([*args, "--no-progress"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split()[-1] == "bound"
    assert [int(line.split()[-1]) for line in lines[2:5]] == bounds
    assert lines[-1].endswith(f"efficiency {report['summary']['efficiency']:.3f}")


def test_teams_csv_has_the_efficiency_last(capsys, tmp_path):
    out = tmp_path / "t.csv"
    args = ["teams", "--team-sizes", "1", "--flock-sizes", "6", "--policies", "strombom"]
    args += ["--episodes", "2", "--max-steps", "50", "--seed", "3", "--csv", str(out)]
    assert main([*args, "--no-progress"]) == 0
    capsys.readouterr()
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[-2:] == ["median_bound_steps", "efficiency"]
    bounds = start_bound_steps(debie2021().replace(n_sheep=6, max_steps=50), [3, 4])
    assert float(rows[0]["median_bound_steps"]) == float(np.median(bounds))
    # none of two 50-step episodes can finish a ~700-step bound: both at the budget
    assert float(rows[0]["efficiency"]) == pytest.approx(float(np.median(bounds)) / 50)


def test_sweep_rows_fill_the_bound_of_old_job_files():
    sc = debie2021().replace(n_sheep=6, max_steps=30)
    seeds = [1000, 1001]
    cfg = SweepConfig(scenario=sc)
    bounds = start_bound_steps(sc, seeds)

    def job(policy: str) -> Job:
        spec = {"kind": "eval", "policy": policy, "level": 0.0, "run": None}
        return Job("eval", f"{policy}-noise-0.0", spec, (sc, seeds))

    def episodes(with_bound: bool) -> list[dict]:
        out = []
        for seed, bound in zip(seeds, bounds, strict=True):
            ep = {"seed": seed, "success": False, "steps": 30, "fitness": 0.5}
            ep |= {"drive": 1, "collect": 29, "rest": 0, "switches": 1}
            if with_bound:
                ep["bound_steps"] = bound
            out.append(ep)
        return out

    new, old = job("strombom"), job("cadsheep")
    res = {new.key: {"episodes": episodes(True)}, old.key: {"episodes": episodes(False)}}
    rows = result_rows(cfg, [new, old], res)
    assert [r["bound_steps"] for r in rows] == bounds + bounds
    summary = {r["policy"]: r for r in summarise_rows(rows)}
    for name in ("strombom", "cadsheep"):
        assert summary[name]["efficiency"] == pytest.approx(float(np.median(bounds)) / 30)
        assert list(summary[name])[-2:] == ["median_bound_steps", "efficiency"]
