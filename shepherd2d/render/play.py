"""The live window: an episode drawn as it runs, with rocks and walls dropped by mouse.

:class:`PlayLoop` holds the state (world, renderer, speed, pause, tool) and has two
methods the event pump calls: :meth:`PlayLoop.handle` for one pygame event and
:meth:`PlayLoop.tick` for one frame (advance the world, draw).  :func:`run` is the pump
(``pygame.event.get``, ``display.flip``, the frame-rate clock); tests drive a loop with
synthetic events instead.  :func:`open_window` is the only place that opens a real window.

- **Obstacles.** A left click drops the tool's obstacle centred on the cursor
  (``World.add_obstacle``: the dog re-plans and the flock's route is rebuilt at once);
  a refused one (on the goal, outside the paddock, leaving no room in the goal region)
  only sets the status line.  A right click removes the obstacle under the cursor.
- **Speed.** ``SPEEDS`` steps per frame; a fraction (1/2, 1/4, 1/8) is one step every
  2, 4, 8 frames: each frame adds the speed to a credit and runs its whole part.
- **Noise.** The actuation noise changes the live episode (``World.set_noise``): the
  world's scenario becomes ``scenario.replace(actuation_noise=x)`` and the kernels' lambda
  is recomputed from it.  Positions, headings and random streams stay as they are, so the
  episode goes on from where it is with the new noise (reset keeps the new level).
- **Reset** (``r``) starts a fresh episode of the scenario with the next seed: obstacles
  dropped by hand are gone, the noise level stays.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pygame

from ..fileio import OutputError, atomic_path
from ..observation import Policy
from ..obstacles import MIN_OBSTACLE_SIZE, CircleObstacle, Obstacle, PolygonObstacle
from ..runner import bind_policy
from ..scenario import Scenario, ScenarioError
from ..world import World
from .colours import FAILURE, FRAME_BG, SUCCESS, TEXT, TEXT_DIM, Colour
from .renderer import Renderer
from .video import check_size

SPEEDS = (0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
"""Steps per frame, slowest first (``left``/``right`` step through them)."""
DEFAULT_SPEED = 2.0
NOISE_STEP = 0.1
"""``n``/``N`` change the actuation noise by this much, within [0, 1]."""
MESSAGE_SECONDS = 4.0
"""How long a status message stays on the window."""
RESIZE_FACTOR = 1.25
"""One wheel notch or ``+``/``-`` scales the tool's obstacle by this factor."""
WALL_THICKNESS = 6.0
"""Thickness of a dropped wall (m); the scenario rules want at least 4 m."""
PICK_PIXELS = 3
"""A right click this close to an obstacle's edge (px) still removes it."""
TOOLS = ("rock", "wall")
HELP = (
    "left click: drop   right click: remove   wheel or +/-: size   w: rock/wall   v: turn wall",
    "space: pause   left/right: speed   n/N: noise -/+   r: next seed   s: screenshot   q: quit",
)


def speed_text(speed: float) -> str:
    """``2 steps/frame``, ``1 step/frame`` or ``1 step per 4 frames``."""
    if speed >= 1:
        n = int(speed)
        return f"{n} step{'s' if n > 1 else ''}/frame"
    return f"1 step per {round(1 / speed)} frames"


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(name).stem or name) or "scenario"


@contextlib.contextmanager
def _sdl_silenced() -> Iterator[None]:
    """While inside, the process's standard error (file descriptor 2, where SDL's C code
    writes its own messages, e.g. "error: XDG_RUNTIME_DIR is invalid or not set") goes
    nowhere: a window that cannot open is this module's one line, nothing else."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no real descriptor 2: nothing to hide
        yield
        return
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 2)
        finally:
            os.close(devnull)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def open_window(size: Sequence[int], caption: str) -> pygame.Surface:
    """Open the window (``pygame.display.set_mode``) and return its surface.

    The render package sets ``SDL_VIDEODRIVER=dummy`` (off-screen drawing) unless the
    user set a driver; SDL reads the variable only when the display starts, so here the
    package's own default is dropped and SDL picks the platform's real driver.  A driver
    the user set (``SDL_VIDEODRIVER=dummy`` in tests, ``x11``, ...) is kept.  Raises
    :class:`RuntimeError` (one line) when no window can be opened.
    """
    from ._sdl import USER_VIDEO_DRIVER

    if USER_VIDEO_DRIVER is None and os.environ.get("SDL_VIDEODRIVER") == "dummy":
        del os.environ["SDL_VIDEODRIVER"]
        if pygame.display.get_init():
            pygame.display.quit()
    try:
        with _sdl_silenced():  # SDL's own complaint (XDG_RUNTIME_DIR...) is no second line
            pygame.display.init()
            screen = pygame.display.set_mode(tuple(size))
    except pygame.error as exc:
        raise RuntimeError(
            f"cannot open a window ({exc}); is there a display? (DISPLAY, or SDL_VIDEODRIVER)"
        ) from None
    if USER_VIDEO_DRIVER is None and pygame.display.get_driver() in ("offscreen", "dummy"):
        pygame.display.quit()  # SDL found no display and fell back to drawing off-screen
        raise RuntimeError(
            "cannot open a window: no display found (set DISPLAY, or SDL_VIDEODRIVER=dummy "
            "for a run without one)"
        )
    pygame.display.set_caption(caption)
    return screen


class PlayLoop:
    """One live episode: its world, renderer, speed, pause state and obstacle tool.

    ``screen`` is the surface drawn on (the window's); by default an off-screen surface
    of :attr:`window_size`.  The frame of ``size`` sits at the top, a status bar of four
    text lines below it.  Screenshots are written into ``shot_dir``.
    """

    def __init__(
        self,
        scenario: Scenario,
        policy: Policy,
        seed: int = 0,
        *,
        size: Sequence[int] = (640, 640),
        speed: float = DEFAULT_SPEED,
        screen: pygame.Surface | None = None,
        shot_dir: str | Path = ".",
    ) -> None:
        if speed not in SPEEDS:
            raise ValueError(f"speed: must be one of {', '.join(f'{s:g}' for s in SPEEDS)}")
        self.size = check_size(size)
        self.scenario = scenario
        self.policy = policy
        self.policy_name = str(getattr(policy, "name", type(policy).__name__))
        self.seed = int(seed)
        self.shot_dir = Path(shot_dir)
        self.screenshot_error: str | None = None
        """Why the last screenshot could not be written (None: it was, or none was tried)."""
        self.renderer = Renderer(scenario, self.size, route=True)
        pygame.font.init()
        w, _ = self.size
        self._font = pygame.font.Font(None, max(12, min(20, round(w / 40))))
        self._big = pygame.font.Font(None, max(18, min(40, round(w / 18))))
        self._line = self._font.get_linesize()
        self._pad = 4
        self.window_size = (w, self.size[1] + 4 * self._line + 2 * self._pad)
        self.screen = screen if screen is not None else pygame.Surface(self.window_size)
        self.speed_index = SPEEDS.index(speed)
        self.paused = False
        self.running = True
        self.tool = TOOLS[0]
        self.vertical = False
        paddock = scenario.paddock_size
        self.rock_radius = max(MIN_OBSTACLE_SIZE / 2, round(paddock / 25))
        self.wall_length = max(4 * WALL_THICKNESS, round(paddock * 0.08))
        self.cursor: tuple[int, int] | None = None
        self.message = ""
        self.message_error = False
        self._message_until = 0.0
        self.frames = 0
        self._credit = 0.0
        self._drawn_t = -1
        self.world = self._new_world()

    # ------------------------------------------------------------------ state

    def _new_world(self) -> World:
        world = World(self.scenario, [self.seed])
        bind_policy(self.policy, world)
        world.observe()
        self._credit = 0.0
        self._drawn_t = -1
        return world

    @property
    def speed(self) -> float:
        """Steps per frame."""
        return SPEEDS[self.speed_index]

    @property
    def noise(self) -> float:
        """The actuation noise the episode runs with."""
        return self.world.scenario.actuation_noise

    def say(self, text: str, *, error: bool = False) -> None:
        """Show ``text`` on the status line for a few seconds."""
        self.message = text
        self.message_error = error
        self._message_until = time.monotonic() + MESSAGE_SECONDS

    def set_noise(self, value: float) -> None:
        """Run the episode on with actuation noise ``value`` (rounded to 0.1, within [0, 1]).

        The world's scenario is replaced by one with the new level and the kernels' lambda
        recomputed from it (``World.set_noise``); nothing else of the world changes.
        """
        value = min(1.0, max(0.0, round(float(value) / NOISE_STEP) * NOISE_STEP))
        value = round(value, 10)
        if value == self.noise:
            return
        self.world.set_noise(actuation=value)
        scenario = self.world.scenario
        self.scenario = scenario
        self.renderer.set_scenario(scenario)
        self.say(f"actuation noise {value:.1f}")

    def reset(self) -> None:
        """A fresh episode with the next seed (dropped obstacles gone, noise kept)."""
        self.seed += 1
        self.world = self._new_world()
        self.say(f"new episode, seed {self.seed}")

    def set_speed(self, index: int) -> None:
        self.speed_index = min(len(SPEEDS) - 1, max(0, int(index)))
        self._credit = 0.0
        self.say(f"speed {speed_text(self.speed)}")

    # ------------------------------------------------------------------ tool

    def tool_text(self) -> str:
        if self.tool == "rock":
            return f"tool: rock r={self.rock_radius:g} m"
        turn = "vertical" if self.vertical else "horizontal"
        return f"tool: wall {self.wall_length:g}x{WALL_THICKNESS:g} m {turn}"

    def resize(self, notches: int) -> None:
        """Scale the tool's obstacle by ``RESIZE_FACTOR ** notches`` (within limits)."""
        factor = RESIZE_FACTOR ** int(notches)
        paddock = self.scenario.paddock_size
        if self.tool == "rock":
            r = round(self.rock_radius * factor * 2) / 2
            self.rock_radius = min(paddock / 4, max(MIN_OBSTACLE_SIZE / 2, r))
        else:
            length = round(self.wall_length * factor)
            self.wall_length = min(paddock, max(2 * WALL_THICKNESS, length))
        self.say(self.tool_text())

    def obstacle_at(self, point: Sequence[float]) -> Obstacle:
        """The tool's obstacle centred on ``point`` (m), dropping in at the current step
        (so after the start only the dog's position matters, not its starting point)."""
        x, y = float(point[0]), float(point[1])
        t = self.world.t
        if self.tool == "rock":
            return CircleObstacle(center=(x, y), radius=self.rock_radius, appear_at=t)
        a, b = self.wall_length / 2, WALL_THICKNESS / 2
        if self.vertical:
            a, b = b, a
        corners = ((x - a, y - b), (x + a, y - b), (x + a, y + b), (x - a, y + b))
        return PolygonObstacle(points=corners, appear_at=t)

    def _in_paddock(self, point: Sequence[float]) -> bool:
        size = self.scenario.paddock_size
        return 0.0 <= point[0] <= size and 0.0 <= point[1] <= size

    def drop(self, pixel: Sequence[int]) -> Obstacle | None:
        """Drop the tool's obstacle centred on ``pixel``; None (and a message) if refused."""
        point = self.renderer.to_world(pixel)
        if not self._in_paddock(point):
            self.say("click inside the paddock to drop an obstacle", error=True)
            return None
        try:
            obstacle = self.obstacle_at(point)
            self.world.add_obstacle(obstacle)
        except (ScenarioError, ValueError) as exc:
            self.say(f"refused: {exc}", error=True)
            return None
        self.say(f"{self.tool} dropped at ({point[0]:.0f}, {point[1]:.0f}); the route is replanned")
        return obstacle

    def remove_at(self, pixel: Sequence[int]) -> Obstacle | None:
        """Remove the (topmost) obstacle under ``pixel``; None (and a message) if none."""
        point = np.asarray(self.renderer.to_world(pixel))
        metres_per_pixel = self.renderer.to_world((1, 0))[0] - self.renderer.to_world((0, 0))[0]
        margin = PICK_PIXELS * metres_per_pixel
        hits = [o for o in self.world.obstacles if o.contains(point, margin)]
        if not hits:
            self.say("no obstacle under the cursor", error=True)
            return None
        obstacle = hits[-1]
        self.world.remove_obstacle(obstacle)
        self.say(f"{obstacle.kind} removed")
        return obstacle

    # ------------------------------------------------------------------ events

    def handle(self, event: pygame.event.Event) -> None:
        """React to one pygame event (keys, mouse, window close)."""
        kind = event.type
        if kind == pygame.QUIT:
            self.running = False
        elif kind == pygame.KEYDOWN:
            self._key(event)
        elif kind == pygame.MOUSEBUTTONDOWN:
            if event.button == 1:
                self.drop(event.pos)
            elif event.button == 3:
                self.remove_at(event.pos)
            self.cursor = tuple(event.pos)
        elif kind == pygame.MOUSEMOTION:
            self.cursor = tuple(event.pos)
        elif kind == pygame.WINDOWLEAVE:
            self.cursor = None
        elif kind == pygame.MOUSEWHEEL and event.y:
            self.resize(1 if event.y > 0 else -1)

    def _key(self, event: pygame.event.Event) -> None:
        key = event.key
        shift = bool(getattr(event, "mod", 0) & pygame.KMOD_SHIFT)
        char = getattr(event, "unicode", "")
        if key in (pygame.K_q, pygame.K_ESCAPE):
            self.running = False
        elif key == pygame.K_SPACE:
            self.paused = not self.paused
            self.say("paused" if self.paused else "running")
        elif key == pygame.K_LEFT:
            self.set_speed(self.speed_index - 1)
        elif key == pygame.K_RIGHT:
            self.set_speed(self.speed_index + 1)
        elif key == pygame.K_n:
            up = shift or char == "N"
            self.set_noise(self.noise + (NOISE_STEP if up else -NOISE_STEP))
        elif key == pygame.K_r:
            self.reset()
        elif key == pygame.K_s:
            self.screenshot()
        elif key == pygame.K_w:
            self.tool = TOOLS[1 - TOOLS.index(self.tool)]
            self.say(self.tool_text())
        elif key == pygame.K_v:
            self.vertical = not self.vertical
            self.say(self.tool_text())
        elif key in (pygame.K_PLUS, pygame.K_EQUALS, pygame.K_KP_PLUS):
            self.resize(1)
        elif key in (pygame.K_MINUS, pygame.K_UNDERSCORE, pygame.K_KP_MINUS):
            self.resize(-1)

    # ------------------------------------------------------------------ frames

    def advance(self) -> int:
        """Run this frame's steps (none when paused or over); returns how many ran."""
        if self.paused or self.world.done:
            return 0
        self._credit += self.speed
        count = int(self._credit)
        self._credit -= count
        done = 0
        world = self.world
        for _ in range(count):
            if world.done:
                break
            try:
                world.step(self.policy(world.observe()))
            except ScenarioError as exc:  # a scenario obstacle that cannot drop in now
                self.say(f"refused: {exc}", error=True)
                continue
            done += 1
        return done

    def tick(self) -> None:
        """One frame: advance the world by the speed, then draw everything."""
        self.advance()
        self.draw()
        self.frames += 1

    def draw(self) -> None:
        """Draw the frame (with the route), the tool under the cursor and the status bar."""
        world = self.world
        frame = self.renderer.draw(world, 0, self.policy_name, record=world.t != self._drawn_t)
        self._drawn_t = world.t
        if self.cursor is not None:
            point = self.renderer.to_world(self.cursor)
            if self._in_paddock(point):
                with contextlib.suppress(ValueError):
                    self.renderer.draw_preview(frame, self.obstacle_at(point))
        s = self.screen
        s.fill(FRAME_BG)
        s.blit(frame, (0, 0))
        if world.done:
            self._draw_result(s)
        self._draw_bar(s)

    def result_text(self) -> str:
        world = self.world
        steps = int(world.steps[0])
        if bool(world.success[0]):
            return f"success in {steps} steps"
        return f"budget spent: {steps} steps, flock not in the goal"

    def _draw_result(self, s: pygame.Surface) -> None:
        colour = SUCCESS if bool(self.world.success[0]) else FAILURE
        lines = [
            self._big.render(self.result_text(), True, colour, FRAME_BG),
            self._font.render("r: next seed   q: quit", True, TEXT, FRAME_BG),
        ]
        w, h = self.size
        height = sum(t.get_height() for t in lines) + 3 * self._pad
        width = max(t.get_width() for t in lines) + 4 * self._pad
        box = pygame.Rect((w - width) // 2, (h - height) // 2, width, height)
        s.fill(FRAME_BG, box)
        pygame.draw.rect(s, colour, box, 2)
        y = box.y + self._pad
        for t in lines:
            s.blit(t, ((w - t.get_width()) // 2, y))
            y += t.get_height() + self._pad

    def _text(self, s: pygame.Surface, text: str, colour: Colour, x: int, y: int) -> int:
        surf = self._font.render(text, True, colour, FRAME_BG)
        s.blit(surf, (x, y))
        return x + surf.get_width() + self._line

    def _draw_bar(self, s: pygame.Surface) -> None:
        pad, line = self._pad, self._line
        y = self.size[1] + pad
        x = self._text(s, speed_text(self.speed), TEXT, pad, y)
        if self.paused:
            x = self._text(s, "PAUSED", FAILURE, x, y)
        x = self._text(s, f"noise {self.noise:.1f}", TEXT, x, y)
        x = self._text(s, self.tool_text(), TEXT, x, y)
        self._text(s, f"seed {self.seed}", TEXT_DIM, x, y)
        for i, text in enumerate(HELP):
            self._text(s, text, TEXT_DIM, pad, y + (i + 1) * line)
        y += 3 * line
        x = pad
        if self.world.done:
            colour = SUCCESS if bool(self.world.success[0]) else FAILURE
            x = self._text(s, self.result_text(), colour, x, y)
        if self.message and time.monotonic() < self._message_until:
            self._text(s, self.message, FAILURE if self.message_error else TEXT, x, y)

    # ------------------------------------------------------------------ files

    def screenshot_path(self) -> Path:
        name = f"play-{_safe_name(self.scenario.name)}-{self.seed}-{self.world.t}.png"
        return self.shot_dir / name

    def screenshot(self) -> Path | None:
        """Write the window as ``play-<scenario>-<seed>-<step>.png`` (atomically)."""
        if self.frames == 0:
            self.draw()
        path = self.screenshot_path()
        try:
            with atomic_path(path) as tmp:
                pygame.image.save(self.screen, str(tmp))
        except (OutputError, OSError, pygame.error) as exc:
            self.screenshot_error = str(exc) if isinstance(exc, OutputError) else f"{path}: {exc}"
            self.say(f"screenshot failed: {exc}", error=True)
            return None
        self.screenshot_error = None
        self.say(f"screenshot {path}")
        return path


def run(
    loop: PlayLoop,
    *,
    fps: float = 60.0,
    frames: int | None = None,
    screenshot_at: int | None = None,
) -> int:
    """The event pump: events to ``loop.handle``, a ``tick`` and a display flip per frame,
    at most ``fps`` frames a second, until the loop stops or ``frames`` frames are drawn
    (a screenshot after frame ``screenshot_at``).  Returns the frames drawn."""
    clock = pygame.time.Clock()
    while loop.running:
        for event in pygame.event.get():
            loop.handle(event)
        if not loop.running:
            break
        loop.tick()
        if loop.frames == screenshot_at:
            loop.screenshot()
        pygame.display.flip()
        if frames is not None and loop.frames >= frames:
            break
        if math.isfinite(fps):
            clock.tick(fps)
    return loop.frames
