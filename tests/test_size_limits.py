"""Every size and number a user gives has a documented bound, checked before any work starts.

Issue 19's examples, each as a class: sizes (levels, flocks, teams, episodes, steps and their
products), the whole teams grid checked first, an explicit ``--max-steps`` that wins over a
preset's budget, numbers outside the physics (paddock, goal radius, obstacle coordinates,
sigma, fps) refused alike on the command line, in files and in the Python API, and JSON
output that is always valid JSON.
"""

from __future__ import annotations

import ast
import json
import math
import time

import pytest
from support import ROOT

from evolve.cli.evolve import main as evolve_main
from evolve.cli.sweep import main as sweep_main
from evolve.core.config import MAX_LEVELS, BudgetError, ConfigError, GAConfig, SweepConfig
from shepherd2d.cli import main
from shepherd2d.obstacles import MAX_COORDINATE, CircleObstacle, PolygonObstacle
from shepherd2d.params import RANGES, Range
from shepherd2d.render import VideoWriter, render_episode
from shepherd2d.scenario import (
    MAX_BATCH_BYTES,
    MAX_DOGS,
    MAX_PADDOCK,
    MAX_SHEEP,
    SCENARIO_FIELDS,
    Scenario,
    ScenarioError,
    batch_bytes,
    debie2021,
    parse_scenario,
    strombom2014,
)
from shepherd2d.world import World


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if a command builds a world: every check must come first."""

    def refuse(*args, **kwargs):
        raise AssertionError("a world was built before the input was checked")

    monkeypatch.setattr("shepherd2d.world.World.__init__", refuse)


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


# ---------------------------------------------------------------------- the ranges themselves


def test_a_range_judges_ints_exactly_and_refuses_every_non_finite_value():
    r = Range(1, 10**17)
    assert r.holds(10**17) and not r.holds(10**17 + 1)  # 10**17 + 1 == 10**17 as floats
    assert not any(Range(0.0, 1.0).holds(v) for v in (math.nan, math.inf, -math.inf, 10**400))
    assert Range(0.0, 1.0, low_open=True).refusal(0.0) == "must lie in (0, 1], got 0.0"
    assert Range(1, 100_000).text == "[1, 100000]"


def test_every_model_parameter_and_numeric_scenario_field_has_a_finite_range():
    for name, r in RANGES.items():
        assert math.isfinite(r.low) and math.isfinite(r.high) and r.low <= r.high, name
    for spec in SCENARIO_FIELDS:
        if spec.kind in ("number", "integer"):
            assert spec.range is not None, spec.path
            assert math.isfinite(spec.range.low) and math.isfinite(spec.range.high)


# ---------------------------------------------------------------------- sizes


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--flock-sizes", "20,1e22"], "--flock-sizes: every value must be a whole number in"),
        (["--flock-sizes", "20,100000000"], f"must lie in [1, {MAX_SHEEP}], got 100000000"),
        (["--flock-sizes", "20," + "9" * 30], "--flock-sizes: every value must lie in"),
        (["--team-sizes", "1,500"], f"--team-sizes: every value must lie in [1, {MAX_DOGS}]"),
        (["--flock-sizes", "20,100000", "--episodes", "50"], "in one batch need about"),
        (["--flock-sizes", "20,5000", "--max-steps", "10000000"], "body-steps"),
    ],
)
def test_teams_sizes_are_refused_before_any_cell_runs(capsys, no_simulation, argv, needle):
    assert main(["teams", *argv, "--no-progress"]) == 2
    assert needle in _one_line(capsys)


def test_the_whole_teams_grid_is_checked_first_and_the_csv_is_kept(capsys, no_simulation, tmp_path):
    csv = tmp_path / "rows.csv"
    csv.write_text("previous\n")
    # 37 dogs fit side by side in strombom2014's 150 m from (5, 5); the 38th does not
    argv = ["teams", "--scenario", "strombom2014", "--team-sizes", "1,38", "--csv", str(csv)]
    assert main(argv) == 2
    err = _one_line(capsys)
    assert "--team-sizes 38 (with --flock-sizes 20): dogs.start[37]" in err
    assert csv.read_text() == "previous\n"


def test_an_explicit_max_steps_wins_over_the_presets_budget(capsys):
    argv = ["teams", "--scenario", "strombom2014", "--max-steps", "10", "--team-sizes", "1"]
    argv += ["--flock-sizes", "20,50", "--episodes", "1", "--policies", "rest", "--json"]
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["median_steps"] for r in rows] == [10.0, 10.0]  # not 630 + 20 N


def test_a_resized_preset_keeps_an_explicit_budget_and_derives_its_own():
    assert strombom2014().for_flock(50).max_steps == 630 + 20 * 50
    assert strombom2014().replace(max_steps=10).for_flock(50).max_steps == 10
    assert strombom2014().replace(max_steps=10).replace(n_sheep=50).max_steps == 10


def test_episodes_times_steps_is_bounded(capsys, no_simulation):
    assert main(["episode", "--episodes", "100000"]) == 2
    assert "--episodes 100000: 100000 episodes of 20 sheep" in _one_line(capsys)
    assert main(["episode", "--episodes", "10000", "--max-steps", "10000000"]) == 2
    assert "more than the 1e+12 one command may simulate" in _one_line(capsys)


@pytest.mark.parametrize(
    "argv",
    [
        ["episode", "--dogs", "2", "--episodes", "1"],
        ["teams", "--team-sizes", "2", "--flock-sizes", "20", "--episodes", "1",
         "--policies", "strombom,POLICY"],
        ["render", "--dogs", "2", "--out", "OUT.mp4"],
    ],
)  # fmt: skip
def test_the_oracles_branches_count_in_the_work(capsys, no_simulation, tmp_path, argv):
    """At 10^7 steps of 22 bodies a command is within the bound; the oracle runs 3 x 2
    dogs x 5000 / 1 batched env-steps per step beside it, which is not."""
    oracle = "lookahead:horizon=5000,every=1"
    argv = [a.replace("POLICY", oracle).replace("OUT", str(tmp_path / "v")) for a in argv]
    argv += ["--max-steps", "10000000"]
    policy = [] if argv[0] == "teams" else ["--policy", oracle]
    assert main([*argv, *policy]) == 2
    line = _one_line(capsys)
    assert "more than the 1e+12 one command may simulate" in line and oracle in line
    if argv[0] == "episode":  # Strombom's same work passes the check: it builds the world
        with pytest.raises(AssertionError, match="a world was built"):
            main([*argv, "--policy", "strombom"])


def test_an_oracles_scratch_world_is_checked_before_the_episodes_run(capsys, no_simulation):
    oracle = "lookahead:horizon=20,every=5"
    assert main(["episode", "--dogs", "64", "--episodes", "100", "--policy", oracle]) == 2
    line = _one_line(capsys)
    assert line.startswith(f"error: --policy {oracle}: its scratch world: 19200 episodes")


def test_a_world_refuses_a_batch_above_the_bound_before_taking_memory():
    seeds = range(MAX_BATCH_BYTES // batch_bytes(1, 20, 1) + 1)
    start = time.perf_counter()
    with pytest.raises(ValueError, match=r"^seeds: \d+ episodes of 20 sheep and 1 dog"):
        World(debie2021(), list(seeds))
    assert time.perf_counter() - start < 10.0  # refused before any episode is built


@pytest.mark.parametrize("keyword", [{"n_sheep": MAX_SHEEP + 1}, {"n_dogs": 10**12}])
def test_counts_beyond_the_table_are_refused_in_the_api(keyword):
    with pytest.raises(ScenarioError, match="must lie in"):
        debie2021().replace(**keyword)
    with pytest.raises(ScenarioError, match="must lie in"):
        debie2021().for_flock(keyword.get("n_sheep", 10**30))
    with pytest.raises(ScenarioError, match="must lie in"):
        debie2021().with_dogs(keyword.get("n_dogs", 10**12))


def test_a_file_count_is_judged_before_anything_is_derived_from_it():
    with pytest.raises(ScenarioError, match=r"^f.toml: dogs.count: must lie in \[1, 64\]"):
        parse_scenario("[dogs]\ncount = 1000000000000\n", source="f.toml")
    with pytest.raises(ScenarioError, match=r"^f.toml: toml: not valid TOML"):
        parse_scenario("[flock]\ncount = " + "9" * 5000 + "\n", source="f.toml")


@pytest.mark.parametrize("spec", ["0:1:1e-9", "0:1:1e-320", "0:1:0.001"])
def test_a_level_range_is_refused_from_its_arithmetic(capsys, tmp_path, spec):
    out = tmp_path / "s"
    start = time.perf_counter()
    assert sweep_main(["--noise-levels", spec, "--out", str(out)]) == 2
    assert time.perf_counter() - start < 5.0  # no list of 10^9 levels was built
    assert f"more than {MAX_LEVELS}" in _one_line(capsys)
    assert not out.exists()


def test_levels_that_would_share_their_runs_seeds_are_refused(capsys, tmp_path):
    assert sweep_main(["--noise-levels", "0,0.001", "--out", str(tmp_path / "s")]) == 2
    assert "would share their seeds" in _one_line(capsys)
    with pytest.raises(ConfigError, match="levels"):
        SweepConfig(scenario=debie2021(), levels=(0.5, 0.504))


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--population", "1e22"], "--population: must be a whole number in [2, 10000]"),
        (["--population", "100000"], "--population: must lie in [2, 10000]"),
        (["--generations", "100000", "--population", "100"], "body-steps"),
        (["--validation-episodes", "100000"], "--validation-episodes: 100000 episodes"),
        (["--heldout", "1000000"], "--heldout: must lie in [0, 100000]"),
        (["--seed", "9" * 30], "--seed: must lie in [0, 9223372036854775807]"),
    ],
)
def test_evolve_sizes_are_refused_before_the_folder_is_made(capsys, tmp_path, argv, needle):
    out = tmp_path / "run"
    assert evolve_main([*argv, "--out", str(out), "--workers", "1"]) == 2
    assert needle in _one_line(capsys)
    assert not out.exists()


def test_a_budget_error_names_every_setting_of_the_product():
    with pytest.raises(BudgetError) as info:
        SweepConfig(scenario=debie2021(), runs=1000, generations=1000)
    assert info.value.factors[:3] == ("levels", "runs", "generations")


# ---------------------------------------------------------------------- numbers outside physics


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--paddock", "1e308"], "--paddock: must lie in [10, 100000], got 1e+308"),
        (["--paddock", "nan"], "--paddock: must lie in [10, 100000], got nan"),
        (["--paddock", "5"], "--paddock: must lie in [10, 100000], got 5.0"),
        (["--goal-radius", "1e308"], "--goal-radius: must lie in (0, 100000]"),
        (["--goal-radius", "600"], "--goal-radius: must be at most the paddock side L = 500"),
        (["--paddock", "10"], "--goal-radius: must be at most the paddock side L = 10"),
        (["--set", "r_s=1e308"], "r_s: must lie in (0, 10000]"),
        (["--set", "n_neighbours=1e22"], "--set n_neighbours: must be a whole number in"),
    ],
)
def test_numbers_outside_the_physics_are_one_line(capsys, no_simulation, argv, needle):
    assert main(["episode", *argv, "--json"]) == 2
    assert needle in _one_line(capsys)


def test_the_same_bounds_hold_in_files_and_in_the_api():
    with pytest.raises(ScenarioError, match=r"^f.toml: paddock.size: must lie in \[10, 100000\]"):
        parse_scenario("[paddock]\nsize = 1e308\n", source="f.toml")
    with pytest.raises(ScenarioError, match=r"paddock\.size: must lie in"):
        debie2021().with_paddock(1e308)
    with pytest.raises(ScenarioError, match=r"paddock\.size: must lie in"):
        debie2021().replace(paddock_size=MAX_PADDOCK * 2)
    with pytest.raises(ScenarioError, match=r"goal\.radius: must be at most the paddock side"):
        debie2021().replace(goal_radius=501.0)


@pytest.mark.parametrize(
    "changes", [{"paddock_size": 1e308}, {"goal_radius": math.inf}, {"n_sheep": 10**9}]
)
def test_a_world_judges_a_scenario_built_directly(changes):
    with pytest.raises(ScenarioError, match=r"^World: (paddock.size|goal.radius|flock.count): "):
        World(Scenario(**changes), [0])


@pytest.mark.parametrize(
    "obstacle",
    [
        '[[obstacles]]\nkind = "circle"\ncenter = [1e308, 100]\nradius = 5\n',
        '[[obstacles]]\nkind = "circle"\ncenter = [100, 100]\nradius = 1e308\n',
        '[[obstacles]]\nkind = "circle"\ncenter = [100, 100]\nradius = -5\n',
        '[[obstacles]]\nkind = "polygon"\npoints = [[0, 0], [1e308, 0], [0, 1e308]]\n',
        '[[obstacles]]\nkind = "circle"\ncenter = [100, 100]\nradius = 5000\n',
        '[[obstacles]]\nkind = "polygon"\npoints = [[200, 200], [2000, 200], [200, 210]]\n',
    ],
)
def test_obstacle_numbers_are_refused_without_reaching_the_geometry_library(obstacle):
    with pytest.raises(ScenarioError, match=r"^f.toml: obstacles\[0\]"):
        parse_scenario(obstacle, source="f.toml")


def test_obstacles_in_the_api_are_bounded_absolutely_and_by_the_paddock():
    with pytest.raises(ValueError, match="center: coordinates must lie in"):
        CircleObstacle(center=(1e308, 0.0), radius=1.0)
    with pytest.raises(ValueError, match="radius: must lie in"):
        CircleObstacle(center=(0.0, 0.0), radius=MAX_COORDINATE * 2)
    with pytest.raises(ValueError, match="points: coordinates must lie in"):
        PolygonObstacle(points=((0.0, 0.0), (1e300, 0.0), (0.0, 1e300)))
    world = World(debie2021().replace(max_steps=5), [0])
    with pytest.raises(ScenarioError, match="beyond"):
        world.add_obstacle(CircleObstacle(center=(300.0, 300.0), radius=5000.0))


def test_sigma_is_bounded_before_a_generation_runs(capsys, tmp_path):
    out = tmp_path / "run"
    assert evolve_main(["--sigma", "1e308", "--out", str(out), "--workers", "1"]) == 2
    assert _one_line(capsys) == "error: --sigma: must lie in (0, 10], got 1e+308\n"
    assert not out.exists()
    with pytest.raises(ConfigError, match=r"^sigma: must lie in \(0, 10\]"):
        GAConfig(sigma=math.inf)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--fps", "0.001", "--out", "{tmp}/v.gif"], "--fps: must lie in [1, 120], got 0.001"),
        (["--fps", "1e-300", "--out", "{tmp}/v.mp4"], "--fps: must lie in [1, 120], got 1e-300"),
        (["--hold", "1e308", "--out", "{tmp}/v.mp4"], "--hold: must lie in [0, 60]"),
        (["--every", "0", "--out", "{tmp}/v.mp4"], "--every: must lie in [1, 10000000]"),
        (["--max-steps", "100000", "--out", "{tmp}/v.gif"], "a GIF of up to 100002 frames"),
    ],
)
def test_render_numbers_are_one_line_and_write_nothing(
    capsys, no_simulation, tmp_path, argv, needle
):
    assert main(["render", *[a.format(tmp=tmp_path) for a in argv]]) == 2
    assert needle in _one_line(capsys)
    assert list(tmp_path.iterdir()) == []


def test_render_bounds_hold_in_the_api(tmp_path):
    from policies import StrombomPolicy

    with pytest.raises(ValueError, match=r"^fps: must lie in \[1, 120\]"):
        VideoWriter(tmp_path / "v.gif", 0.001)
    with pytest.raises(ValueError, match=r"^fps: must lie in \[1, 120\]"):
        render_episode(debie2021(), StrombomPolicy(), 0, tmp_path / "v.mp4", fps=1e-300)
    with pytest.raises(ValueError, match=r"^every: must be a whole number"):
        render_episode(debie2021(), StrombomPolicy(), 0, tmp_path / "v.mp4", every=math.inf)
    with pytest.raises(ValueError, match=r"^hold: must lie in \[0, 60\]"):
        render_episode(debie2021(), StrombomPolicy(), 0, tmp_path / "v.mp4", hold=1e300)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- JSON


def _strict(text: str):
    def refuse(name: str):
        raise AssertionError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_json_output_is_strict_json_at_the_bounds(capsys):
    argv = ["episode", "--paddock", "100000", "--goal-radius", "100000", "--max-steps", "2"]
    assert main([*argv, "--json", "--no-progress"]) == 0
    data = _strict(capsys.readouterr().out)
    assert data["config"]["scenario"]["paddock_size"] == 100000.0


def _json_calls_without_allow_nan_false() -> list[str]:
    found = []
    for package in ("shepherd2d", "evolve", "policies", "tools", "examples"):
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text(), filename=str(path))
            for node in ast.walk(tree):
                if (
                    isinstance(node, ast.Call)
                    and isinstance(node.func, ast.Attribute)
                    and node.func.attr in ("dump", "dumps")
                    and isinstance(node.func.value, ast.Name)
                    and node.func.value.id == "json"
                ):
                    strict = any(
                        k.arg == "allow_nan"
                        and isinstance(k.value, ast.Constant)
                        and k.value.value is False
                        for k in node.keywords
                    )
                    if not strict:
                        found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return found


def test_every_json_writer_refuses_nan_and_infinity():
    """``json.dumps`` writes NaN and Infinity, which are not JSON, unless told not to."""
    assert _json_calls_without_allow_nan_false() == []
