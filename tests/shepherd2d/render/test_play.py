"""The live window (``python -m shepherd2d play``), headless: SDL's dummy driver (conftest)
and synthetic pygame events posted to the queue and pumped into ``PlayLoop.handle``."""

from __future__ import annotations

import os

import imageio.v3 as iio
import numpy as np
import pygame
import pytest

from policies import StrombomPolicy
from shepherd2d.cli import main
from shepherd2d.kernel_params import P_LAMBDA, param_vector
from shepherd2d.obstacles import CircleObstacle, PolygonObstacle
from shepherd2d.render import Renderer
from shepherd2d.render import play as play_module
from shepherd2d.render.play import SPEEDS, WALL_THICKNESS, PlayLoop
from shepherd2d.scenario import debie2021, load_scenario
from shepherd2d.world import World

SIZE = (256, 256)


@pytest.fixture(autouse=True)
def _display():
    assert os.environ["SDL_VIDEODRIVER"] == "dummy"
    pygame.display.init()
    pygame.event.clear()
    yield
    pygame.display.quit()


@pytest.fixture
def loop(tmp_path):
    return PlayLoop(debie2021(), StrombomPolicy(), 0, size=SIZE, shot_dir=tmp_path)


def send(loop: PlayLoop, *events: pygame.event.Event) -> None:
    """Post ``events`` to pygame's queue and pump the queue into the loop, as ``run`` does."""
    for event in events:
        pygame.event.post(event)
    for event in pygame.event.get():
        loop.handle(event)


def click(pos, button: int = 1) -> pygame.event.Event:
    return pygame.event.Event(pygame.MOUSEBUTTONDOWN, button=button, pos=tuple(pos))


def key(k: int, char: str = "", mod: int = 0) -> pygame.event.Event:
    return pygame.event.Event(pygame.KEYDOWN, key=k, mod=mod, unicode=char)


# ---------------------------------------------------------------------- coordinates


def test_pixel_world_mapping_round_trips():
    renderer = Renderer(debie2021(), size=(320, 256))
    metres_per_px = renderer.to_world((1, 0))[0] - renderer.to_world((0, 0))[0]
    assert metres_per_px > 0
    for px in [(0, 0), (17, 203), (160, 128), (319, 255)]:
        assert renderer.to_pixel(renderer.to_world(px)) == px
    rng = np.random.default_rng(0)
    for xy in rng.uniform(0, 500, (50, 2)):
        back = renderer.to_world(renderer.to_pixel(xy))
        assert np.all(np.abs(np.subtract(back, xy)) <= metres_per_px / 2 + 1e-9)
    # y points up: the paddock's lower-left corner is below and left of its upper-right one
    (x0, y0), (x1, y1) = renderer.to_pixel((0, 0)), renderer.to_pixel((500, 500))
    assert x0 < x1 and y0 > y1


# ---------------------------------------------------------------------- obstacles


def test_left_click_drops_a_rock_where_clicked_and_right_click_removes_it(loop):
    assert loop.world.obstacles == [] and loop.world.route.cells == 0
    pixel = loop.renderer.to_pixel((150.0, 160.0))
    send(loop, click(pixel))
    (rock,) = loop.world.obstacles
    assert isinstance(rock, CircleObstacle)
    assert rock.center == pytest.approx(loop.renderer.to_world(pixel))
    assert rock.center == pytest.approx((150.0, 160.0), abs=2.0)
    assert rock.radius == loop.rock_radius
    assert loop.world.route.cells > 0  # the route is rebuilt round it at once
    loop.tick()  # the dog plans round it
    send(loop, click(pixel, button=3))
    assert loop.world.obstacles == [] and "removed" in loop.message
    send(loop, click(pixel, button=3))  # nothing left there
    assert "no obstacle" in loop.message


def test_a_rock_on_the_goal_is_refused_with_a_message(loop):
    send(loop, click(loop.renderer.to_pixel(loop.scenario.goal)))
    assert loop.world.obstacles == []
    assert loop.message_error and "goal" in loop.message
    loop.tick()  # still running, message drawn
    assert loop.running


def test_a_click_off_the_paddock_drops_nothing(loop):
    send(loop, click((1, 1)))
    assert loop.world.obstacles == [] and "paddock" in loop.message


def test_wall_tool_turns_and_sizes(loop):
    send(loop, key(pygame.K_w, "w"))
    assert loop.tool == "wall"
    length = loop.wall_length
    send(loop, click(loop.renderer.to_pixel((250.0, 300.0))))
    (wall,) = loop.world.obstacles
    assert isinstance(wall, PolygonObstacle)
    x0, y0, x1, y1 = wall.bounds()
    assert (x1 - x0, y1 - y0) == pytest.approx((length, WALL_THICKNESS))
    send(loop, key(pygame.K_v, "v"), click(loop.renderer.to_pixel((100.0, 350.0))))
    x0, y0, x1, y1 = loop.world.obstacles[-1].bounds()
    assert (x1 - x0, y1 - y0) == pytest.approx((WALL_THICKNESS, length))
    send(loop, pygame.event.Event(pygame.MOUSEWHEEL, x=0, y=1, flipped=False))
    assert loop.wall_length > length and "wall" in loop.message


def test_wheel_and_plus_minus_resize_the_rock(loop):
    r = loop.rock_radius
    send(loop, pygame.event.Event(pygame.MOUSEWHEEL, x=0, y=1, flipped=False))
    assert loop.rock_radius > r
    send(loop, key(pygame.K_MINUS, "-"), key(pygame.K_MINUS, "-"))
    assert loop.rock_radius < r
    for _ in range(30):
        send(loop, key(pygame.K_MINUS, "-"))
    assert loop.rock_radius == 2.0  # the 4 m minimum diameter
    send(loop, key(pygame.K_EQUALS, "+"))
    assert loop.rock_radius > 2.0 and f"r={loop.rock_radius:g} m" in loop.tool_text()


# ---------------------------------------------------------------------- keys


def test_space_pauses(loop):
    loop.tick()
    t = loop.world.t
    assert t > 0
    send(loop, key(pygame.K_SPACE, " "))
    assert loop.paused
    for _ in range(5):
        loop.tick()
    assert loop.world.t == t
    send(loop, key(pygame.K_SPACE, " "))
    loop.tick()
    assert loop.world.t > t


def test_left_right_change_the_steps_per_frame(loop):
    start = loop.speed
    send(loop, key(pygame.K_RIGHT))
    assert loop.speed == 2 * start
    t = loop.world.t
    for _ in range(3):
        loop.tick()
    assert loop.world.t == t + 3 * loop.speed
    for _ in range(len(SPEEDS)):
        send(loop, key(pygame.K_LEFT))
    assert loop.speed == SPEEDS[0] == 0.125  # one step every 8 frames
    t = loop.world.t
    for _ in range(16):
        loop.tick()
    assert loop.world.t == t + 2


def test_n_and_shift_n_change_the_noise_shown_and_used(loop):
    assert loop.noise == 0.0
    send(loop, key(pygame.K_n, "N", pygame.KMOD_LSHIFT), key(pygame.K_n, "N", pygame.KMOD_LSHIFT))
    assert loop.noise == 0.2
    assert loop.world.scenario.actuation_noise == 0.2
    assert loop.renderer.scenario.actuation_noise == 0.2  # the frame's noise line
    expected = param_vector(debie2021().replace(actuation_noise=0.2))
    assert np.array_equal(loop.world.params, expected) and expected[P_LAMBDA] > 0
    send(loop, key(pygame.K_n, "n"))
    assert loop.noise == 0.1
    for _ in range(3):
        send(loop, key(pygame.K_n, "n"))
    assert loop.noise == 0.0  # never below 0
    for _ in range(12):
        send(loop, key(pygame.K_n, "N", pygame.KMOD_RSHIFT))
    assert loop.noise == 1.0  # nor above 1


def test_a_live_noise_change_runs_as_that_noise_from_the_start(tmp_path):
    """Changed before the first step, the episode is the one of the scenario with that noise."""
    loop = PlayLoop(debie2021(), StrombomPolicy(), 4, size=SIZE, speed=1.0, shot_dir=tmp_path)
    for _ in range(6):
        send(loop, key(pygame.K_n, "N", pygame.KMOD_SHIFT))
    for _ in range(40):
        loop.tick()
    twin = World(debie2021().replace(actuation_noise=0.6), [4])
    policy = StrombomPolicy()
    for _ in range(40):
        twin.step(policy(twin.observe()))
    assert np.array_equal(loop.world.pos, twin.pos)


def test_r_resets_with_the_next_seed(loop):
    send(loop, click(loop.renderer.to_pixel((150.0, 160.0))))
    send(loop, key(pygame.K_n, "N", pygame.KMOD_SHIFT))
    loop.tick()
    send(loop, key(pygame.K_r, "r"))
    assert loop.seed == 1 and loop.world.seeds == [1] and loop.world.t == 0
    assert loop.world.obstacles == []  # a fresh episode of the scenario
    assert loop.noise == 0.1  # the noise level stays
    fresh = World(debie2021().replace(actuation_noise=0.1), [1])
    assert np.array_equal(loop.world.pos, fresh.pos)


def test_s_writes_a_png_screenshot(loop, tmp_path):
    for _ in range(3):
        loop.tick()
    send(loop, key(pygame.K_s, "s"))
    path = tmp_path / f"play-debie2021-0-{loop.world.t}.png"
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left
    image = iio.imread(path)
    assert image.shape[:2] == (loop.window_size[1], loop.window_size[0])
    assert "screenshot" in loop.message


@pytest.mark.parametrize(
    "event",
    [key(pygame.K_q, "q"), key(pygame.K_ESCAPE, "\x1b"), pygame.event.Event(pygame.QUIT)],
    ids=["q", "escape", "close"],
)
def test_q_escape_and_the_close_button_end_the_loop(loop, event):
    send(loop, event)
    assert not loop.running


def test_the_end_shows_the_result_and_waits(tmp_path):
    scenario = debie2021().replace(max_steps=12)
    loop = PlayLoop(scenario, StrombomPolicy(), 0, size=SIZE, speed=4.0, shot_dir=tmp_path)
    for _ in range(5):
        loop.tick()
    assert loop.world.done and loop.world.t == 12
    assert "budget spent" in loop.result_text()
    loop.tick()
    assert loop.world.t == 12 and loop.running
    send(loop, key(pygame.K_r, "r"))
    loop.tick()
    assert loop.seed == 1 and loop.world.t == 4


def test_the_pump_runs_a_window_for_a_number_of_frames(tmp_path):
    loop = PlayLoop(load_scenario("wall_gap"), StrombomPolicy(), 0, size=SIZE, shot_dir=tmp_path)
    loop.screen = play_module.open_window(loop.window_size, "test")
    assert pygame.display.get_driver() == "dummy"  # the user's (conftest's) choice is kept
    pygame.event.post(click(loop.renderer.to_pixel((250.0, 150.0))))
    assert play_module.run(loop, fps=1000, frames=4, screenshot_at=3) == 4
    assert len(loop.world.obstacles) == 3
    assert [p.name for p in tmp_path.iterdir()] == ["play-wall_gap-0-6.png"]


# ---------------------------------------------------------------------- command line


def test_play_command_runs_headless(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["play", "--scenario", "wall_gap", "--size", "256x256", "--frames", "5"]
    code = main([*argv, "--screenshot-at", "5", "--speed", "4", "--noise", "0.3"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert out.strip() == "wall_gap: seed 0, policy strombom, 5 frames: stopped at step 20"
    assert [p.name for p in tmp_path.iterdir()] == ["play-wall_gap-0-20.png"]


@pytest.mark.parametrize(
    "args",
    [
        ["--size", "100x100"],
        ["--size", "big"],
        ["--fps", "0"],
        ["--fps", "nan"],
        ["--frames", "0"],
        ["--speed", "3"],
        ["--frames", "3", "--screenshot-at", "5"],
        ["--screenshot-at", "0"],
        ["--policy", "nosuch"],
        ["--noise", "2"],
        ["--scenario", "nosuch"],
        ["--seed", "-1"],
    ],
)
def test_play_bad_input_is_one_line_exit_2(tmp_path, capsys, monkeypatch, args):
    def no_simulation(*_args, **_kwargs):
        raise AssertionError("simulation started before the input was validated")

    monkeypatch.setattr(play_module, "World", no_simulation)
    monkeypatch.chdir(tmp_path)
    code = main(["play", *args])
    _, err = capsys.readouterr()
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


def test_the_packages_own_dummy_driver_is_dropped_for_the_window(monkeypatch):
    """Left to choose (no SDL_VIDEODRIVER from the user), the window asks SDL for a real
    driver; with no display at all that is a one-line error, not an invisible window."""
    from shepherd2d.render import _sdl

    monkeypatch.setattr(_sdl, "USER_VIDEO_DRIVER", None)
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # as the render package set it
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="cannot open a window"):
        play_module.open_window((256, 256), "test")
    assert "SDL_VIDEODRIVER" not in os.environ
