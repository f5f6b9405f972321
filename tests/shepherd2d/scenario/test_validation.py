"""Obstacle geometry a scenario file may not hold, refused with one line naming the field."""

from __future__ import annotations

import math

import pytest

from shepherd2d.obstacles import MAX_POLYGON_VERTICES, PolygonObstacle
from shepherd2d.scenario import ScenarioError, parse_scenario


def polygon_file(points, extra: str = "") -> str:
    body = ", ".join(f"[{x}, {y}]" for x, y in points)
    return f'[[obstacles]]\nkind = "polygon"\npoints = [{body}]\n{extra}'


@pytest.mark.parametrize(
    ("points", "message"),
    [
        # an L whose horizontal arm is 1 m thick (its average thickness is not)
        (
            [(100, 300), (200, 300), (200, 301), (110, 301), (110, 400), (100, 400)],
            "thinner than 4.0 m somewhere",
        ),
        # a figure-eight touching itself at one vertex
        ([(200, 300), (210, 300), (205, 305), (210, 310), (200, 310), (205, 305)], "touches"),
        # a zero-width spike out of a square
        (
            [(200, 300), (220, 300), (220, 320), (210, 320), (210, 340), (210, 320), (200, 320)],
            "crosses or touches itself",
        ),
        # a symmetric bow-tie: self-crossing, not "zero area"
        (
            [(200, 300), (210, 310), (210, 300), (200, 310)],
            "crosses or touches itself at (205, 305)",
        ),
        # a repeated vertex
        ([(200, 300), (220, 300), (220, 300), (220, 320), (200, 320)], "point 2 repeats"),
    ],
)
def test_bad_polygons_are_refused(points, message):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(polygon_file(points), source="bad.toml")
    assert info.value.field == "obstacles[0].points"
    assert message in str(info.value)


def test_a_wall_enclosing_the_goal_corner_is_refused():
    wall = [(0, 60), (60, 60), (60, 0), (70, 0), (70, 70), (0, 70)]
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]: cuts .* off from the goal"):
        parse_scenario(polygon_file(wall), source="pen.toml")


def test_a_wall_with_a_gap_is_fine():
    wall = [(0, 200), (400, 200), (400, 210), (0, 210)]  # leaves 100 m open on the right
    parse_scenario(polygon_file(wall), source="gap.toml")


def test_a_dropped_obstacle_on_the_goal_region_is_refused_at_load():
    notch = [(3, 0), (40, 0), (40, 40), (0, 40), (0, 3), (3, 3)]
    with pytest.raises(ScenarioError, match=r"goal\.radius"):
        parse_scenario(polygon_file(notch, "appear_at = 500\n"), source="drop.toml")


def test_huge_polygons_are_refused_and_the_largest_allowed_one_is_accepted():
    def star(n):
        return [
            (
                250 + 100 * (1 + 0.3 * (i % 2)) * math.cos(2 * math.pi * i / n),
                250 + 100 * (1 + 0.3 * (i % 2)) * math.sin(2 * math.pi * i / n),
            )
            for i in range(n)
        ]

    with pytest.raises(ScenarioError, match=f"more than the {MAX_POLYGON_VERTICES} allowed"):
        parse_scenario(polygon_file(star(1000)), source="huge.toml")
    assert len(PolygonObstacle(points=tuple(star(MAX_POLYGON_VERTICES))).points) == 256


def test_a_gap_too_narrow_for_the_flock_is_refused_unless_the_route_is_off():
    left = [(0, 100), (245, 100), (245, 110), (0, 110)]  # a 10 m gap: a body passes,
    right = [(255, 100), (500, 100), (500, 110), (255, 110)]  # a 20-sheep flock does not
    text = polygon_file(left) + polygon_file(right)
    with pytest.raises(ScenarioError, match=r"no way to the goal at least 29\.5 m wide"):
        parse_scenario(text, source="narrow.toml")
    parse_scenario(text + "[model]\nroute = false\n", source="narrow.toml")
    wide = [(0, 100), (220, 100), (220, 110), (0, 110)]
    parse_scenario(polygon_file(wide) + polygon_file(right), source="wide.toml")  # 35 m
