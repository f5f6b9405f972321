"""Several dogs: shares, the driving arc, the coordinated policy, per-dog metrics."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from policies import get_policy
from policies.heuristics import StrombomPolicy
from policies.teams import CoordinatedPolicy
from shepherd2d.cli import main as cli_main
from shepherd2d.observation import COLLECT, DRIVE, Decision
from shepherd2d.runner import run_episodes, run_world
from shepherd2d.scenario import debie2021
from shepherd2d.teams import arc_half_angle, drive_angles, own_straggler, shares
from shepherd2d.world import World


def _team(m: int, n: int = 30, **kw):
    return debie2021().replace(n_sheep=n, **kw).with_dogs(m)


# ------------------------------------------------------------------------------ shares


def test_shares_nearest_dog_by_hand():
    sheep = np.array([[[0.0, 0.0], [1.0, 0.0], [10.0, 0.0], [11.0, 0.0]]])
    dogs = np.array([[[-1.0, 0.0], [12.0, 0.0]]])
    assert shares(sheep, dogs).tolist() == [[0, 0, 1, 1]]


def test_a_dog_without_sheep_takes_the_nearest_of_the_largest_share():
    sheep = np.array([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]])
    # dog 1 and dog 2 stand behind dog 0: every sheep is nearest to dog 0 at first
    dogs = np.array([[[-1.0, 0.0], [-1.0, 5.0], [-1.0, -9.0]]])
    owner = shares(sheep, dogs)[0].tolist()
    assert sorted(set(owner)) == [0, 1, 2]  # everyone has a sheep
    # dog 1 is nearest to sheep 0 ... but takes the one of dog 0's share nearest to itself
    d1 = [math.hypot(x + 1.0, 5.0) for x in (0.0, 1.0, 2.0, 3.0)]
    assert owner.index(1) == int(np.argmin(d1))
    assert owner.count(0) == 2


def test_no_two_dogs_fetch_one_sheep_and_one_dog_is_strombom():
    for m in (1, 2, 3, 4):
        world = World(_team(m), list(range(6)))
        policy = CoordinatedPolicy()
        for _ in range(60):
            obs = world.observe()
            d = policy(obs)
            for k in range(world.n_episodes):
                collecting = d.collect_index[k][d.behaviour[k] == COLLECT]
                assert len(set(collecting.tolist())) == len(collecting)
            world.step(d)
    one = _team(1)
    a = run_episodes(one, StrombomPolicy(), [4, 5], trace=True)
    b = run_episodes(one, get_policy("coordinated"), [4, 5], trace=True)
    assert a[0] == b[0] and np.array_equal(a[1].sheep, b[1].sheep)


def test_own_straggler_is_the_furthest_of_the_share():
    world = World(_team(2), [3])
    obs = world.observe()
    index, far = own_straggler(obs)
    sheep = obs.perceived.mean(axis=1)[0]
    gcm = obs.gcm.mean(axis=1)[0]
    owner = shares(obs.perceived.mean(axis=1), obs.dogs)[0]
    for j in range(2):
        mine = np.flatnonzero(owner == j)
        d = np.linalg.norm(sheep[mine] - gcm, axis=1)
        assert index[0, j] == mine[np.argmax(d)]
        assert far[0, j] == pytest.approx(d.max())


# ------------------------------------------------------------------------------ the arc


def test_arc_half_angle_by_hand():
    # R / d = sqrt(N / pi) / sqrt(N) = 1 / sqrt(pi) whatever N, with the default factor
    assert arc_half_angle(50, 2.0) == pytest.approx(math.asin(1 / math.sqrt(math.pi)))
    assert arc_half_angle(50, 2.0, drive_offset_factor=0.5) == pytest.approx(math.pi / 2)


def test_drivers_spread_over_the_arc_in_their_order_round_the_flock():
    world = World(_team(3), [0])
    obs = world.observe()
    driving = np.ones((1, 3), dtype=bool)
    angles = drive_angles(obs, driving, 0.5)
    assert sorted(angles[0].tolist()) == pytest.approx([-0.5, 0.0, 0.5])
    # the dogs stand left to right along the bottom wall; their angle off the line behind
    # the flock (GCM - goal) keeps that order
    gcm = obs.gcm.mean(axis=1)[0]
    base = math.atan2(*(gcm - obs.goal)[::-1])
    where = [
        (math.atan2(*(obs.dogs[0, j] - gcm)[::-1]) - base + math.pi) % (2 * math.pi) - math.pi
        for j in range(3)
    ]
    assert np.argsort(where).tolist() == np.argsort(angles[0]).tolist()
    one = drive_angles(obs, np.array([[True, False, False]]), 0.5)
    assert one.tolist() == [[0.0, 0.0, 0.0]]  # a lone driver takes Strombom's point


def test_drive_angle_turns_the_driving_point_round_the_gcm():
    sc = _team(1)
    world = World(sc, [0])
    obs = world.observe()
    turn = 0.7
    world.step(Decision(behaviour=np.array([[DRIVE]]), drive_angle=np.array([[turn]])))
    c = obs.gcm[0, 0]
    u = (c - np.asarray(sc.goal)) / np.linalg.norm(c - np.asarray(sc.goal))
    rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    expect = c + sc.model.drive_offset_factor * sc.model.r_a * math.sqrt(sc.n_sheep) * rot @ u
    lo, hi = sc.model.dog_radius, sc.paddock_size - sc.model.dog_radius
    if lo <= expect[0] <= hi and lo <= expect[1] <= hi:  # admissible: no flank search
        assert world.target[0, 0] == pytest.approx(expect)


@pytest.mark.parametrize(
    ("angle", "message"),
    [
        ([[4.0]], "not an angle in"),
        ([[math.nan]], "not an angle in"),
        ([[0.1, 0.2]], "expected shape"),
        ([["a"]], "expected numbers"),
    ],
)
def test_bad_drive_angles_are_refused_and_change_nothing(angle, message):
    world = World(_team(1), [0])
    before = world.pos.copy()
    with pytest.raises(ValueError, match=message):
        world.step(Decision(behaviour=np.array([[DRIVE]]), drive_angle=np.array(angle)))
    assert np.array_equal(world.pos, before) and world.t == 0


# ------------------------------------------------------------------------------ metrics


def test_per_dog_metrics_sum_to_the_totals():
    world = World(_team(3, max_steps=300), [1, 2])
    run_world(world, CoordinatedPolicy())
    for m in world.metrics():
        assert len(m.drive_per_dog) == 3 and len(m.path_per_dog) == 3
        assert sum(m.drive_per_dog) == m.drive and sum(m.collect_per_dog) == m.collect
        assert sum(m.rest_per_dog) == m.rest and sum(m.switches_per_dog) == m.switches
        assert m.dog_path == pytest.approx(sum(m.path_per_dog))
        for j in range(3):
            assert m.drive_per_dog[j] + m.collect_per_dog[j] + m.rest_per_dog[j] == m.steps


def test_episode_json_lists_per_dog_and_table_names_totals(capsys):
    assert cli_main(["episode", "--dogs", "2", "--max-steps", "50", "--json", "--no-progress"]) == 0
    ep = json.loads(capsys.readouterr().out)["episodes"][0]
    assert len(ep["path_per_dog"]) == 2 and sum(ep["drive_per_dog"]) == ep["drive"]
    assert cli_main(["episode", "--dogs", "2", "--max-steps", "50", "--no-progress"]) == 0
    assert "totals over the 2 dogs" in capsys.readouterr().out


def test_teams_command_writes_csv(tmp_path, capsys):
    out = tmp_path / "t.csv"
    argv = ["teams", "--team-sizes", "1,2", "--flock-sizes", "10", "--episodes", "2"]
    argv += ["--max-steps", "100", "--csv", str(out), "--no-progress"]
    assert cli_main(argv) == 0
    lines = out.read_text().splitlines()
    assert lines[0].startswith("policy,dogs,sheep") and len(lines) == 1 + 2 * 2


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--team-sizes", "0"], "--team-sizes: every value must lie in [1, 64], got 0"),
        (
            ["--flock-sizes", "x"],
            "--flock-sizes: every value must be a whole number in [1, 100000]",
        ),
        (["--dogs", "2"], "--dogs/--sheep: teams sets them per cell"),
        (["--policies", "nope"], "unknown policy 'nope'"),
        (["--csv", "out.txt"], "--csv must name a .csv file"),
    ],
)
def test_teams_bad_input_one_line(extra, message, capsys):
    assert cli_main(["teams", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_renderer_gives_each_dog_its_colour():
    from shepherd2d.render import Renderer
    from shepherd2d.render.colours import DOG_COLOURS

    def colours_in(m: int) -> set[tuple[int, int, int]]:
        sc = _team(m)
        world = World(sc, [0])
        world.step(CoordinatedPolicy()(world.observe()))
        frame = Renderer(sc, size=(320, 320)).frame(world, 0)
        return {tuple(int(c) for c in px) for px in frame.reshape(-1, 3)}

    three = colours_in(3)
    assert all(DOG_COLOURS[j] in three for j in range(3))
    assert not any(c in colours_in(1) for c in DOG_COLOURS[:3])  # one dog: drawn as before


@pytest.mark.slow
def test_evolve_with_two_dogs_records_them(tmp_path):
    from evolve.cli.evolve import main as evolve_main
    from policies.policy_file import load_policy

    out = tmp_path / "run"
    argv = ["--dogs", "2", "--sheep", "12", "--generations", "1", "--population", "4"]
    argv += ["--episodes-per-eval", "1", "--validation-episodes", "2", "--heldout", "2"]
    argv += ["--max-steps", "200", "--no-video", "--no-progress", "--out", str(out)]
    assert evolve_main(argv) == 0
    policy = load_policy(out / "best.pt")
    assert policy.metadata["dogs"] == 2 and policy.metadata["scenario"]["n_dogs"] == 2
    world = World(_team(2, n=12, max_steps=30), [0])
    decision = policy(world.observe())
    assert decision.drive_angle is not None and decision.collect_index.shape == (1, 2)


def test_dogs_flag_starts_them_side_by_side(capsys):
    import json as _json

    argv = ["episode", "--dogs", "3", "--max-steps", "1", "--json", "--no-progress"]
    assert cli_main(argv) == 0
    starts = _json.loads(capsys.readouterr().out)["config"]["scenario"]["dog_start"]
    assert [round(b[0] - a[0], 9) for a, b in itertools.pairwise(starts)] == [4.0, 4.0]
    assert len({tuple(p) for p in starts}) == 3
