"""Scenario files: presets, overrides and one-line validation errors."""

from __future__ import annotations

import textwrap

import pytest

from shepherd2d.obstacles import is_convex, signed_area
from shepherd2d.scenario import (
    ScenarioError,
    debie2021,
    example_names,
    load_scenario,
    parse_scenario,
    strombom2014,
)

FULL = """
preset = "debie2021"
[paddock]
size = 500.0
[goal]
position = [0.0, 0.0]
radius = 30.0
[flock]
count = 20
spawn = [[125.0, 125.0], [375.0, 375.0]]
[dogs]
count = 1
start = [[0.0, 0.0]]
[noise]
actuation = 0.3
perception = 0.2
[episode]
max_steps = 1500
[model]
r_s = 60.0
noise_model = "literal"
[[obstacles]]
kind = "circle"
center = [250.0, 100.0]
radius = 25.0
[[obstacles]]
kind = "polygon"
points = [[100.0, 300.0], [160.0, 300.0], [160.0, 320.0], [100.0, 320.0]]
appear_at = 40
"""


def test_full_schema_parses_and_overrides_the_preset():
    sc = parse_scenario(FULL, source="full.toml")
    assert sc.max_steps == 1500 and sc.actuation_noise == 0.3 and sc.perception_noise == 0.2
    assert sc.model.r_s == 60.0 and sc.model.noise_model == "literal"
    assert sc.model.r_a == debie2021().model.r_a
    assert len(sc.obstacles) == 2 and sc.obstacles[1].appear_at == 40


def test_presets_follow_model_notes():
    paper, classic = debie2021(), strombom2014()
    assert (paper.paddock_size, paper.n_sheep, paper.max_steps) == (500.0, 20, 2000)
    assert paper.spawn == ((125.0, 125.0), (375.0, 375.0))
    assert (classic.paddock_size, classic.goal_radius) == (150.0, 15.0)
    assert classic.max_steps == 630 + 20 * 20
    assert strombom2014().replace(n_sheep=50).max_steps == 630 + 20 * 50
    assert (
        parse_scenario('preset = "strombom2014"\n[flock]\ncount = 10\n', source="s.toml").max_steps
        == 830
    )


def test_shipped_examples_load():
    names = example_names()
    assert {"wall_gap", "rocks", "l_wall"} <= set(names)
    for name in names:
        assert load_scenario(name).obstacles


def test_non_convex_polygon_is_decomposed_into_convex_pieces():
    poly = load_scenario("l_wall").obstacles[0]
    pieces = poly.convex_pieces()
    assert len(pieces) >= 2
    assert all(is_convex(piece) for piece in pieces)
    assert not is_convex(poly.points)
    assert sum(signed_area(piece) for piece in pieces) == pytest.approx(signed_area(poly.points))


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[paddock]\nsize = 500.0\ncolour = 'red'\n", "paddock.colour"),
        ("[padock]\nsize = 1.0\n", "padock"),
        ("[paddock]\nsize = 'big'\n", "paddock.size"),
        ("[paddock]\nsize = -5.0\n", "paddock.size"),
        ("[goal]\nposition = [600.0, 0.0]\n", "goal.position"),
        ("[goal]\nposition = [1.0]\n", "goal.position"),
        ("[flock]\nspawn = [[400.0, 400.0], [600.0, 600.0]]\n", "flock.spawn"),
        ("[flock]\ncount = 2.5\n", "flock.count"),
        ("[flock]\ncount = 0\n", "flock.count"),
        ("[dogs]\ncount = 2\nstart = [[0.0, 0.0]]\n", "dogs.start"),
        ("[noise]\nactuation = 1.5\n", "noise.actuation"),
        ("[episode]\nmax_steps = 0\n", "episode.max_steps"),
        ("[model]\nr_z = 1.0\n", "model.r_z"),
        ("[model]\nr_s = -1.0\n", "model.r_s"),
        ("[model]\nnoise_model = 'loud'\n", "model.noise_model"),
        ("[[obstacles]]\nkind = 'circle'\ncenter = [5.0, 5.0]\nradius = 20.0\n", "obstacles[0]"),
        ("[[obstacles]]\nkind = 'square'\n", "obstacles[0].kind"),
        (
            "[[obstacles]]\nkind = 'circle'\ncenter = [200.0, 50.0]\nradius = 1.0\n",
            "obstacles[0].radius",
        ),
        (
            "[[obstacles]]\nkind = 'polygon'\npoints = [[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], "
            "[0.0, 10.0]]\n",
            "obstacles[0].points",
        ),
        (
            "[[obstacles]]\nkind = 'polygon'\npoints = [[100.0, 100.0], [300.0, 100.0], "
            "[300.0, 101.0], [100.0, 101.0]]\n",
            "obstacles[0].points",
        ),
        (
            "[[obstacles]]\nkind = 'polygon'\npoints = [[120.0, 120.0], [380.0, 120.0], "
            "[380.0, 380.0], [120.0, 380.0]]\n",
            "flock.spawn",
        ),
        ("preset = 'nowhere'\n", "preset"),
        ("this is not toml", "toml"),
    ],
)
def test_bad_scenarios_name_file_and_field(text, field):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source="bad.toml")
    assert info.value.field == field
    message = str(info.value)
    assert message.startswith(f"bad.toml: {field}: ") and "\n" not in message


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(ScenarioError, match="no such preset or file"):
        load_scenario(str(tmp_path / "missing.toml"))
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(str(binary))


def test_scenario_file_round_trip(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(textwrap.dedent(FULL))
    sc = load_scenario(str(path))
    assert sc.name == "mine" and sc.to_dict()["obstacles"][0]["radius"] == 25.0


def test_for_flock_grows_the_paddock_and_goal_with_the_flock():
    """Hand-computed: 10,000 sheep need a paddock of 500 sqrt(10000 / 500) = 2236.1 m and
    a goal radius of 1.5 r_a sqrt(N) = 1.5 * 2 * 100 = 300 m; 20 sheep change nothing."""
    from shepherd2d.scenario import FLOCK_DENSITY_N, debie2021

    base = debie2021()
    assert base.for_flock(20) == base
    big = base.for_flock(10_000)
    assert FLOCK_DENSITY_N == 500
    assert big.paddock_size == 2236.1 and big.goal_radius == 300.0 and big.n_sheep == 10_000
    assert big.spawn[0][0] == pytest.approx(125.0 * 2236.1 / 500.0)
    for bad in (0, -5, 2.5, "x", True):
        with pytest.raises(ScenarioError, match=r"flock\.count"):
            base.for_flock(bad)
    mid = base.for_flock(500)
    assert mid.paddock_size == 500.0 and mid.goal_radius == round(1.5 * 2.0 * 500**0.5, 1)


@pytest.mark.slow
def test_ten_thousand_sheep_run_from_the_command_line():
    import json
    import subprocess
    import sys

    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "shepherd2d",
            "episode",
            "--sheep",
            "10000",
            "--paddock",
            "2236.1",
            "--goal-radius",
            "300",
            "--max-steps",
            "3",
            "--json",
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    episode = json.loads(proc.stdout)["episodes"][0]
    assert episode["steps"] == 3 and not episode["success"]


def test_one_table_of_keywords_and_one_reading_for_files_and_arguments():
    """The readers of shepherd2d.scenario.fields serve files, Scenario.replace and the
    env keywords: the same value is refused alike, worded for where it came from."""
    import dataclasses

    import numpy as np

    from shepherd2d.scenario import SCENARIO_KEYWORDS, Scenario

    fields = [f.name for f in dataclasses.fields(Scenario) if f.name != "name"]
    assert list(SCENARIO_KEYWORDS) == fields
    with pytest.raises(
        ScenarioError, match=r"^bad\.toml: flock\.count: expected an integer, got float$"
    ):
        parse_scenario("[flock]\ncount = 2.5\n", source="bad.toml")
    with pytest.raises(
        ScenarioError, match=r"^<arguments>: flock\.count: expected an integer, got 2\.5 \(float\)$"
    ):
        debie2021().replace(n_sheep=2.5)
    # replace reads what it is given into the types a scenario holds
    sc = debie2021().replace(
        goal=[10, 10], paddock_size=400, spawn=np.array([[100, 100], [300, 300]])
    )
    assert sc.goal == (10.0, 10.0) and isinstance(sc.goal[0], float)
    assert sc.paddock_size == 400.0 and isinstance(sc.paddock_size, float)
    assert sc.spawn == ((100.0, 100.0), (300.0, 300.0)) and hash(sc)
    with pytest.raises(
        TypeError, match=r"Scenario\.replace: unexpected keyword argument\(s\) nope"
    ):
        debie2021().replace(nope=1)
    with pytest.raises(ScenarioError, match=r"flock\.count"):  # was a bare ValueError from int()
        strombom2014().replace(n_sheep="x")
