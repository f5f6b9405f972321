"""Headless rendering: frames, videos, the render command and the env's rgb_array mode."""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import shepherd2d  # noqa: F401  (registers Shepherd2D-v0)
from policies import StrombomPolicy, get_policy
from shepherd2d.cli import main
from shepherd2d.cli.common import UsageError
from shepherd2d.cli.render import parse_size
from shepherd2d.fileio import OutputError
from shepherd2d.render import Renderer, colours, render_episode, write_video
from shepherd2d.render import episode as episode_module
from shepherd2d.render.surfaces import rgb_surface, surface_array
from shepherd2d.runner import run_episodes
from shepherd2d.scenario import debie2021, load_scenario
from shepherd2d.world import World

SMALL = (160, 160)


def read_frames(path) -> np.ndarray:
    frames = iio.imread(path, index=None)
    return frames[..., :3]


def expected_frames(steps: int, every: int) -> int:
    return 1 + math.ceil(steps / every)


# ---------------------------------------------------------------------- frames


def test_frame_shape_dtype_and_content():
    scenario = debie2021()
    world = World(scenario, [0])
    renderer = Renderer(scenario, size=(256, 160))
    frame = renderer.frame(world, 0, "strombom")
    assert frame.shape == (160, 256, 3)
    assert frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10
    policy = StrombomPolicy()
    for _ in range(5):
        world.step(policy(world.observe()))
    later = renderer.frame(world, 0, "strombom")
    assert later.shape == frame.shape and not np.array_equal(later, frame)
    renderer.close()


@pytest.mark.parametrize("size", [(641, 640), (640, 0), (48, 48), (640, 5000), (640,), "abc"])
def test_renderer_refuses_bad_sizes(size):
    with pytest.raises(ValueError, match="size"):
        Renderer(debie2021(), size=size)


def test_parse_size():
    assert parse_size("320x160") == (320, 160)
    assert parse_size("320X160") == (320, 160)
    for text in ("641x640", "garbage", "640", "640x640x3", "-16x16", "0x0"):
        with pytest.raises(UsageError, match="--size"):
            parse_size(text)


def test_y_axis_points_up():
    """A dog placed low-left is drawn in the lower-left of the image, high-right upper-right."""
    low = debie2021().replace(dog_start=((60.0, 20.0),))
    high = debie2021().replace(dog_start=((440.0, 480.0),))
    frames = [Renderer(sc, size=(320, 320)).frame(World(sc, [0]), 0, "x") for sc in (low, high)]
    differs = np.any(frames[0] != frames[1], axis=-1)  # same sheep (same seed): only the dog
    centres = []
    for frame in frames:
        dog = differs & np.all(frame == colours.NEUTRAL, axis=-1)  # neutral before any step
        rows, cols = np.nonzero(dog)
        assert len(rows) > 0
        centres.append((rows.mean(), cols.mean()))
    (low_row, low_col), (high_row, high_col) = centres
    assert low_row > 160 and low_col < 160  # image rows grow downwards
    assert high_row < 160 and high_col > 160
    goal = np.all(frames[0] == colours.GOAL_FILL, axis=-1)  # the goal is at (0, 0)
    rows, cols = np.nonzero(goal)
    assert len(rows) > 0 and rows.mean() > 160 and cols.mean() < 160


def test_frame_only_reads_the_world():
    scenario = debie2021().replace(perception_noise=0.5, actuation_noise=0.5)
    world = World(scenario, [2])
    policy = StrombomPolicy()
    renderer = Renderer(scenario, size=SMALL)
    for _ in range(3):
        world.step(policy(world.observe()))
    before = {
        name: getattr(world, name).copy()
        for name in ("pos", "heading", "rng", "_perceived", "_gcm", "target", "behaviour")
    }
    observed_at = world._observed_at
    for _ in range(3):
        renderer.frame(world, 0, "strombom")
    for name, value in before.items():
        assert np.array_equal(getattr(world, name), value), name
    assert world._observed_at == observed_at


def stepped_world(scenario, steps: int = 5) -> World:
    world = World(scenario, [1])
    policy = StrombomPolicy()
    for _ in range(steps):
        world.step(policy(world.observe()))
    return world


def test_frame_is_the_composition_of_its_layers():
    scenario = debie2021().replace(perception_noise=0.4)
    world = stepped_world(scenario)
    renderer = Renderer(scenario, size=SMALL)
    frame = renderer.frame(world, 0, "strombom")  # records one trail point
    world.step(StrombomPolicy()(world.observe()))
    frame = renderer.frame(world, 0, "strombom")  # two trail points: the trail is drawn
    view = renderer.snapshot(world, 0)
    s = rgb_surface(renderer.size)
    renderer.draw_paddock(s)
    renderer.draw_goal(s)
    renderer.draw_obstacles(s, world.obstacles)
    renderer.draw_walls(s)
    renderer.draw_noise_levels(s)
    renderer.draw_legend(s)
    renderer.draw_trail(s)
    renderer.draw_perception(s, view)
    renderer.draw_sheep(s, view)
    renderer.draw_dogs(s, view)
    renderer.draw_hud(s, view, "strombom")
    assert np.array_equal(surface_array(s), frame)
    renderer.close()


SNAPSHOT_LAYERS = ("perception", "sheep", "dogs", "hud")


@pytest.mark.parametrize(
    "layer", ["goal", "obstacles", "walls", "noise_levels", "legend", "trail", *SNAPSHOT_LAYERS]
)
def test_each_layer_draws_on_its_own(layer):
    scenario = debie2021().replace(perception_noise=0.4, obstacles=load_scenario("rocks").obstacles)
    world = stepped_world(scenario)
    renderer = Renderer(scenario, size=SMALL)
    for _ in range(2):  # two trail points
        renderer.frame(world, 0, "strombom")
        world.step(StrombomPolicy()(world.observe()))
    s = rgb_surface(renderer.size)
    renderer.draw_paddock(s)
    blank = surface_array(s)
    draw = getattr(renderer, f"draw_{layer}")
    if layer == "obstacles":
        draw(s, world.obstacles)
    elif layer in SNAPSHOT_LAYERS:
        draw(s, renderer.snapshot(world, 0))
    else:
        draw(s)
    assert not np.array_equal(surface_array(s), blank), layer
    assert s.get_clip() == s.get_rect()  # a layer leaves no clipping behind
    renderer.close()


def test_the_route_layer_is_optional_and_off_by_default():
    scenario = load_scenario("wall_gap")
    world = stepped_world(scenario, 50)
    plain, routed = Renderer(scenario, size=SMALL), Renderer(scenario, size=SMALL, route=True)
    assert not plain.route
    frame, with_route = plain.frame(world, 0, "strombom"), routed.frame(world, 0, "strombom")
    assert not np.array_equal(frame, with_route)
    # the route from the flock goes through the gap (y = 100..110, x = 220..280) to the goal
    points = np.asarray(routed.route_points(world.route, world.sheep[0].mean(axis=0)))
    assert np.allclose(points[-1], scenario.goal)
    assert any(220 < x < 280 and 80 < y < 130 for x, y in points[1:-1])
    # without obstacles there is no route, and nothing to draw
    open_world = stepped_world(debie2021(), 5)
    assert Renderer(debie2021(), size=SMALL).route_points(open_world.route, (250, 250)) == []
    assert np.array_equal(
        Renderer(debie2021(), size=SMALL).frame(open_world, 0, "x"),
        Renderer(debie2021(), size=SMALL, route=True).frame(open_world, 0, "x"),
    )


def test_the_route_layer_draws_on_its_own():
    scenario = load_scenario("wall_gap")
    world = stepped_world(scenario, 50)
    renderer = Renderer(scenario, size=SMALL, route=True)
    s = rgb_surface(renderer.size)
    renderer.draw_paddock(s)
    blank = surface_array(s)
    renderer.draw_route(s, renderer.snapshot(world, 0))
    assert not np.array_equal(surface_array(s), blank)
    assert s.get_clip() == s.get_rect()


def test_set_scenario_changes_only_the_noise_shown():
    renderer = Renderer(debie2021(), size=SMALL)
    world = World(debie2021(), [0])
    before = renderer.frame(world, 0, "x")
    renderer.set_scenario(debie2021().replace(actuation_noise=0.5))
    assert not np.array_equal(renderer.frame(world, 0, "x"), before)
    with pytest.raises(ValueError, match="noise"):
        renderer.set_scenario(debie2021().replace(goal_radius=40.0))


@pytest.mark.slow  # 1.3-1.9 s: make test-fast stays under 2 minutes (CI runs every test)
def test_importing_the_renderer_does_not_import_policies():
    code = (
        "import shepherd2d.render, sys; "
        "assert 'policies' not in sys.modules; "
        "assert not any(m.startswith(('policies', 'evolve', 'gymnasium', 'shepherd2d.cli')) "
        "for m in sys.modules), sorted(sys.modules)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_render_episode_wants_a_policy_object_not_a_name(tmp_path, monkeypatch):
    def no_simulation(*_args, **_kwargs):
        raise AssertionError("simulation started before the input was validated")

    monkeypatch.setattr(episode_module, "World", no_simulation)
    with pytest.raises(TypeError, match="get_policy"):
        render_episode(debie2021(), "strombom", 0, tmp_path / "x.gif", size=SMALL, progress=False)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- episodes and videos


def test_rendering_leaves_metrics_unchanged(tmp_path):
    scenario = debie2021().replace(max_steps=150, actuation_noise=0.6, perception_noise=0.3)
    rendered = render_episode(
        scenario,
        StrombomPolicy(),
        5,
        tmp_path / "a.gif",
        fps=20,
        size=SMALL,
        every=10,
        progress=False,
    )
    plain, _ = run_episodes(scenario, StrombomPolicy(), [5])
    assert rendered == plain
    assert len(read_frames(tmp_path / "a.gif")) == expected_frames(150, 10)


def test_compare_side_by_side_holds_the_shorter_episode(tmp_path):
    # The flock starts next to the goal: Strombom pens it in ~50 steps, resting never does.
    scenario = debie2021().replace(
        spawn=((20.0, 20.0), (40.0, 40.0)), max_steps=80, dog_start=((100.0, 100.0),)
    )
    out = tmp_path / "cmp.gif"
    metrics = render_episode(
        scenario,
        get_policy("strombom"),
        1,
        out,
        size=SMALL,
        every=7,
        compare=get_policy("rest"),
        progress=False,
    )
    assert metrics == [
        run_episodes(scenario, get_policy(name), [1])[0][0] for name in ("strombom", "rest")
    ]
    short, long_ = metrics
    assert short.success and short.steps < 80 and long_.steps == 80
    frames = read_frames(out)
    assert frames.shape[1:] == (160, 320, 3)
    assert len(frames) == expected_frames(80, 7)
    held = frames[math.ceil(short.steps / 7) :, :, :160]  # drawn after Strombom ended
    assert len(held) >= 2 and all(np.array_equal(f, held[0]) for f in held)
    assert not np.array_equal(frames[-1, :, 160:], frames[-2, :, 160:])  # "rest" goes on
    assert not np.array_equal(frames[1, :, :160], frames[2, :, :160])


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_interrupted_write_leaves_no_file(tmp_path, suffix):
    frame = np.zeros((64, 64, 3), dtype=np.uint8)

    def frames():
        yield frame
        yield frame + 50
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError, match="interrupted"):
        write_video(frames(), tmp_path / f"x{suffix}", fps=10)
    assert list(tmp_path.iterdir()) == []


def test_write_video_refuses_other_formats(tmp_path):
    with pytest.raises(OutputError, match=r"x\.avi"):
        write_video([np.zeros((64, 64, 3), dtype=np.uint8)], tmp_path / "x.avi", fps=10)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- command line


@pytest.mark.parametrize(
    ("name", "size", "width"), [("ep.gif", "160x160", 160), ("ep.mp4", "192x160", 192)]
)
def test_cli_writes_a_video(tmp_path, capsys, name, size, width):
    out = tmp_path / name
    code = main(
        [
            "render",
            "--max-steps",
            "60",
            "--every",
            "5",
            "--size",
            size,
            "--seed",
            "2",
            "--noise",
            "0.6",
            "--perception-noise",
            "0.2",
            "--fps",
            "20",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    stdout, _ = capsys.readouterr()
    assert code == 0
    assert "strombom: success no, steps 60" in stdout
    frames = read_frames(out)
    assert frames.shape == (expected_frames(60, 5), 160, width, 3)
    assert [p.name for p in tmp_path.iterdir()] == [name]  # no temporary file left


@pytest.mark.parametrize(
    "args",
    [
        ["--out", "{tmp}/x.avi"],
        ["--out", "{tmp}/x"],
        ["--out", "{tmp}/missing/x.gif"],
        ["--out", "{tmp}/x.gif", "--size", "641x640"],
        ["--out", "{tmp}/x.gif", "--size", "garbage"],
        ["--out", "{tmp}/x.mp4", "--every", "0"],
        ["--out", "{tmp}/x.mp4", "--fps", "0"],
        ["--out", "{tmp}/x.gif", "--fps", "60"],
        ["--out", "{tmp}/x.gif", "--compare", "strombom"],
        ["--out", "{tmp}/x.gif", "--compare", "strombom,nosuch"],
        ["--out", "{tmp}/x.gif", "--policy", "nosuch"],
        ["--out", "{tmp}/x.gif", "--noise", "2"],
        ["--out", "{tmp}/x.gif", "--every", "two"],
    ],
)
def test_cli_bad_input_is_one_line_exit_2_and_no_file(tmp_path, capsys, monkeypatch, args):
    def no_simulation(*_args, **_kwargs):
        raise AssertionError("simulation started before the input was validated")

    monkeypatch.setattr(episode_module, "World", no_simulation)
    argv = ["render", *(a.format(tmp=tmp_path) for a in args), "--no-progress"]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors (a non-integer --every)
        code = exc.code
    _, err = capsys.readouterr()
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- environment


def test_env_rgb_array_frames_and_check_env():
    env = gym.make("Shepherd2D-v0", render_mode="rgb_array", render_size=SMALL, max_steps=40)
    base = env.unwrapped
    base.reset(seed=0)
    first = base.render()
    assert first.shape == (160, 160, 3) and first.dtype == np.uint8
    for _ in range(5):
        base.step(0)
    assert not np.array_equal(base.render(), first)
    check_env(base)  # includes the render check
    env.close()
    assert base._renderer is None
    assert gym.make("Shepherd2D-v0").unwrapped.render() is None  # no render mode
