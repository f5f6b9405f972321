"""Headless episode rendering: frames as numpy arrays, videos as .mp4 or .gif.

Drawing happens on an off-screen ``pygame.Surface`` (no window, no audio); a frame
is an ``(H, W, 3)`` uint8 array.  The renderer only reads the world, so a rendered
episode has exactly the metrics of the same episode run without rendering.

``python -m shepherd2d render --policy strombom --noise 0.6 --seed 3 --out media/x.gif``
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np
import pygame

from .fileio import OutputError, atomic_path
from .metrics import EpisodeMetrics
from .observation import BEHAVIOURS, Policy
from .obstacles import CircleObstacle, Obstacle
from .scenario import Scenario
from .world import World

__all__ = [
    "VIDEO_FORMATS",
    "Renderer",
    "VideoWriter",
    "check_output",
    "check_size",
    "render_episode",
    "write_video",
]

Colour = tuple[int, int, int]

VIDEO_FORMATS = (".mp4", ".gif")
SIZE_STEP = 16
"""Frame sides must be multiples of this (the H.264 macro-block size)."""
MIN_SIDE, MAX_SIDE = 64, 4096
TRAIL_LENGTH = 60
"""Dog positions kept for the trail (one per ``frame()`` call)."""
MAX_FPS = 120.0
MAX_GIF_FPS = 50.0
"""Browsers slow GIF frame delays under 20 ms down to 100 ms."""

# ---------------------------------------------------------------------- colours

FRAME_BG: Colour = (238, 238, 232)
PADDOCK: Colour = (226, 236, 212)
WALL: Colour = (70, 70, 70)
GOAL_FILL: Colour = (186, 222, 160)
GOAL_EDGE: Colour = (70, 140, 50)
OBSTACLE_FILL: Colour = (128, 116, 104)
OBSTACLE_EDGE: Colour = (72, 62, 52)
PENDING_EDGE: Colour = (150, 140, 130)
SHEEP_OUT: Colour = (255, 255, 255)
SHEEP_IN: Colour = (30, 110, 30)
SHEEP_EDGE: Colour = (50, 50, 50)
PERCEIVED: Colour = (150, 150, 150)
GCM: Colour = (20, 20, 20)
F_N: Colour = (230, 120, 0)
TEXT: Colour = (30, 30, 30)
TEXT_DIM: Colour = (100, 100, 100)
SUCCESS: Colour = (30, 130, 30)
FAILURE: Colour = (190, 40, 40)
NEUTRAL: Colour = (110, 110, 110)
BEHAVIOUR_COLOURS: tuple[Colour, ...] = ((214, 39, 40), (31, 119, 180), (148, 103, 189))
"""drive, collect, rest (indexed by the behaviour code)."""
TRAIL: Colour = (120, 90, 60)


def _mix(a: Colour, b: Colour, t: float) -> Colour:
    return (
        round(a[0] + (b[0] - a[0]) * t),
        round(a[1] + (b[1] - a[1]) * t),
        round(a[2] + (b[2] - a[2]) * t),
    )


# ---------------------------------------------------------------------- validation


def check_size(size: Sequence[int]) -> tuple[int, int]:
    """``(W, H)`` as ints, each a multiple of 16 in [64, 4096]; ValueError otherwise."""
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError(f"size: expected (width, height), got {size!r}") from None
    if tuple(size) != (w, h):
        raise ValueError(f"size: expected whole numbers, got {size!r}")
    for name, v in (("width", w), ("height", h)):
        if not (MIN_SIDE <= v <= MAX_SIDE) or v % SIZE_STEP:
            raise ValueError(
                f"size: {name} {v} must be a multiple of {SIZE_STEP} between "
                f"{MIN_SIDE} and {MAX_SIDE}"
            )
    return w, h


def check_output(path: str | Path) -> str:
    """The video format (``".mp4"`` or ``".gif"``) of ``path``, which must be writable.

    Raises :class:`OutputError` (one line naming the path) for another extension, a
    missing or unwritable folder, or a path that is a folder.
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        raise OutputError(
            f"{target}: unsupported video format {target.suffix or '(none)'!r} (use .mp4 or .gif)"
        )
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{target}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise OutputError(f"{target}: folder {folder} is not writable")
    if target.is_dir():
        raise OutputError(f"{target}: is a folder, not a file")
    return suffix


def check_fps(fps: float, suffix: str) -> float:
    fps = float(fps)
    if not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise ValueError(f"fps: must lie in (0, {MAX_FPS:g}], got {fps:g}")
    if suffix == ".gif" and fps > MAX_GIF_FPS:
        raise ValueError(
            f"fps: at most {MAX_GIF_FPS:g} for a GIF (browsers slow shorter "
            f"frame delays down), got {fps:g}"
        )
    return fps


# ---------------------------------------------------------------------- renderer


class Renderer:
    """Draws one episode of a :class:`World` into ``(H, W, 3)`` uint8 frames.

    The static part (paddock, walls, goal, obstacles, legend, noise levels) is drawn
    once into a background surface and blitted every frame; it is redrawn only when
    the world's obstacles change (an obstacle dropping in mid-episode).  The world is
    only read: ``frame()`` never calls ``world.observe()`` or touches its RNG.
    """

    def __init__(self, scenario: Scenario, size: Sequence[int] = (640, 640)) -> None:
        self.scenario = scenario
        self.size = self.width, self.height = check_size(size)
        pygame.font.init()
        w, h = self.size
        short = min(w, h)
        self._font = pygame.font.Font(None, max(10, min(26, round(short / 28))))
        self._line = self._font.get_linesize()
        self._pad = max(2, round(short / 80))
        self._surface = _rgb_surface(self.size)
        self._background = _rgb_surface(self.size)
        self._text_cache: dict[tuple[str, Colour], pygame.Surface] = {}
        self._trail: deque[np.ndarray] = deque(maxlen=TRAIL_LENGTH)
        self._trail_key: tuple[int, int] | None = None
        self._trail_t = 0
        self._bg_key: tuple[int, ...] | None = None
        self._legend = self._legend_items()
        legend_lines = self._layout_legend()
        hud_h = 2 * self._line + self._pad
        legend_h = len(legend_lines) * self._line + self._pad
        self._hud_h = hud_h
        side = max(8, min(w - 2 * self._pad, h - hud_h - legend_h - 2 * self._pad))
        self._side = side
        self._ox = (w - side) // 2
        self._oy = hud_h + self._pad + (h - hud_h - legend_h - 2 * self._pad - side) // 2
        self._legend_y = h - legend_h + self._pad // 2
        self._legend_lines = legend_lines
        size_m = scenario.paddock_size
        self._scale = side / size_m
        model = scenario.model
        self._r_sheep = max(2, round(model.sheep_radius * self._scale), round(short / 150))
        self._r_dog = max(3, round(model.dog_radius * self._scale), round(short / 100))
        self._sprites = {
            colour: self._disc(self._r_sheep, colour, SHEEP_EDGE)
            for colour in (SHEEP_OUT, SHEEP_IN)
        }
        self._dot = self._disc(max(1, self._r_sheep // 2), PERCEIVED, None)
        self._goal = np.asarray(scenario.goal, dtype=float)

    # -------------------------------------------------------------- helpers

    def _px(self, xy: np.ndarray) -> np.ndarray:
        """World (..., 2) metres, y up -> integer pixel coordinates, y down."""
        xy = np.asarray(xy, dtype=float)
        out = np.empty(xy.shape, dtype=np.int64)
        out[..., 0] = np.rint(self._ox + xy[..., 0] * self._scale)
        out[..., 1] = np.rint(self._oy + (self.scenario.paddock_size - xy[..., 1]) * self._scale)
        return out

    def _pt(self, xy: Sequence[float]) -> tuple[int, int]:
        p = self._px(np.asarray(xy))
        return int(p[0]), int(p[1])

    @staticmethod
    def _disc(radius: int, fill: Colour, edge: Colour | None) -> pygame.Surface:
        d = 2 * radius + 1
        key = (255, 0, 255)
        sprite = _rgb_surface((d, d))
        sprite.fill(key)
        pygame.draw.circle(sprite, edge if edge is not None else fill, (radius, radius), radius)
        if edge is not None and radius > 1:
            pygame.draw.circle(sprite, fill, (radius, radius), radius - 1)
        sprite.set_colorkey(key)
        return sprite

    def _text(self, text: str, colour: Colour = TEXT, bg: Colour = FRAME_BG) -> pygame.Surface:
        key = (text, colour)
        surf = self._text_cache.get(key)
        if surf is None:
            if len(self._text_cache) > 512:
                self._text_cache.clear()
            surf = self._font.render(text, True, colour, bg)
            self._text_cache[key] = surf
        return surf

    # -------------------------------------------------------------- legend

    def _legend_items(self) -> list[tuple[str, Callable[[pygame.Surface, int, int], None]]]:
        r = max(2, round(self._line / 5))

        def disc(
            fill: Colour, edge: Colour | None = SHEEP_EDGE, radius: int = r
        ) -> Callable[[pygame.Surface, int, int], None]:
            def draw(s: pygame.Surface, x: int, y: int) -> None:
                pygame.draw.circle(s, edge or fill, (x, y), radius)
                if edge is not None:
                    pygame.draw.circle(s, fill, (x, y), max(1, radius - 1))

            return draw

        def cross(s: pygame.Surface, x: int, y: int) -> None:
            _draw_x(s, BEHAVIOUR_COLOURS[0], x, y, r + 1)

        def square(s: pygame.Surface, x: int, y: int) -> None:
            pygame.draw.rect(s, BEHAVIOUR_COLOURS[0], (x - r, y - r, 2 * r + 1, 2 * r + 1), 1)

        def gcm(s: pygame.Surface, x: int, y: int) -> None:
            pygame.draw.circle(s, F_N, (x, y), r + 2, 1)
            _draw_plus(s, GCM, x, y, r + 1)

        dog_r = r + 1
        items = [
            ("sheep", disc(SHEEP_OUT)),
            ("in goal", disc(SHEEP_IN)),
            ("dog: drive", disc(BEHAVIOUR_COLOURS[0], (0, 0, 0), dog_r)),
            ("collect", disc(BEHAVIOUR_COLOURS[1], (0, 0, 0), dog_r)),
            ("rest", disc(BEHAVIOUR_COLOURS[2], (0, 0, 0), dog_r)),
            ("target", cross),
            ("way-point", square),
            ("GCM + f_N", gcm),
        ]
        if self.scenario.perception_noise > 0:
            items.append(("perceived", disc(PERCEIVED, None, max(1, r // 2))))
        return items

    def _layout_legend(self) -> list[list[tuple[int, int]]]:
        """Items per line as (item index, x); lines wrap to the frame width."""
        sym = self._line
        gap = max(4, self._line // 2)
        lines: list[list[tuple[int, int]]] = [[]]
        x = self._pad
        for i, (label, _) in enumerate(self._legend):
            width = sym + self._font.size(label)[0]
            if lines[-1] and x + width > self.width - self._pad:
                lines.append([])
                x = self._pad
            lines[-1].append((i, x))
            x += width + gap
        return lines

    # -------------------------------------------------------------- background

    def _draw_background(self, present: Sequence[Obstacle]) -> None:
        bg = self._background
        bg.fill(FRAME_BG)
        side, ox, oy = self._side, self._ox, self._oy
        paddock = pygame.Rect(ox, oy, side + 1, side + 1)
        bg.fill(PADDOCK, paddock)
        bg.set_clip(paddock)
        centre = self._pt(self.scenario.goal)
        radius = max(1, round(self.scenario.goal_radius * self._scale))
        pygame.draw.circle(bg, GOAL_FILL, centre, radius)
        pygame.draw.circle(bg, GOAL_EDGE, centre, radius, max(1, self._r_sheep // 2))
        present_ids = {id(o) for o in present}
        for obstacle in self.scenario.obstacles:  # not yet dropped in: a faint outline
            if id(obstacle) not in present_ids:
                self._draw_obstacle(bg, obstacle, None, PENDING_EDGE)
        for obstacle in present:
            self._draw_obstacle(bg, obstacle, OBSTACLE_FILL, OBSTACLE_EDGE)
        bg.set_clip(None)
        wall = max(2, round(side / 160))
        pygame.draw.rect(bg, WALL, paddock.inflate(2 * wall, 2 * wall), wall)
        # static heads-up text: noise levels (second line, left)
        sc = self.scenario
        noise = f"noise: actuation {sc.actuation_noise:g}, perception {sc.perception_noise:g}"
        bg.blit(self._text(noise, TEXT_DIM), (self._pad, self._pad // 2 + self._line))
        # legend
        for line_no, line in enumerate(self._legend_lines):
            y = self._legend_y + line_no * self._line
            for i, x in line:
                label, draw = self._legend[i]
                draw(bg, x + self._line // 2, y + self._line // 2)
                bg.blit(self._text(label, TEXT_DIM), (x + self._line, y))

    def _draw_obstacle(
        self, surf: pygame.Surface, obstacle: Obstacle, fill: Colour | None, edge: Colour
    ) -> None:
        width = max(1, round(self._side / 320))
        if isinstance(obstacle, CircleObstacle):
            centre = self._pt(obstacle.center)
            radius = max(1, round(obstacle.radius * self._scale))
            if fill is not None:
                pygame.draw.circle(surf, fill, centre, radius)
            pygame.draw.circle(surf, edge, centre, radius, width)
        else:
            pts = [tuple(p) for p in self._px(np.asarray(obstacle.points)).tolist()]
            if fill is not None:
                pygame.draw.polygon(surf, fill, pts)
            pygame.draw.polygon(surf, edge, pts, width)

    def _sync_background(self, world: World) -> None:
        key = tuple(id(o) for o in world.obstacles)
        if key != self._bg_key:
            self._draw_background(world.obstacles)
            self._bg_key = key

    # -------------------------------------------------------------- frame

    def frame(self, world: World, episode: int = 0, policy_name: str = "") -> np.ndarray:
        """Draw episode ``episode`` of ``world`` as it is now; returns an (H, W, 3) uint8 array."""
        k = int(episode)
        self._sync_background(world)
        s = self._surface
        s.blit(self._background, (0, 0))
        n, m = world.n_sheep, world.n_dogs
        pos = world.pos[k]
        sheep, dogs = pos[:n], pos[n:]
        stepped = int(world.steps[k]) > 0
        observation = world.last_observation
        behaviour = world.last_behaviour[k] if stepped else None

        # trail: one point per frame() call, reset when a new episode starts
        key = (id(world), k)
        if key != self._trail_key or world.t < self._trail_t:
            self._trail.clear()
        self._trail_key = key
        self._trail_t = world.t
        self._trail.append(dogs.copy())
        pad = self._pad
        s.set_clip(pygame.Rect(self._ox, self._oy, self._side + 1, self._side + 1))
        if len(self._trail) > 1:
            trail = self._px(np.asarray(self._trail))  # (T, M, 2)
            count = len(trail)
            chunks = 4
            edges = np.linspace(0, count - 1, chunks + 1).round().astype(int)
            width = max(1, self._r_dog // 3)
            for j in range(m):
                for c in range(chunks):
                    a, b = edges[c], edges[c + 1]
                    if b <= a:
                        continue
                    colour = _mix(PADDOCK, TRAIL, (c + 1) / chunks)
                    pygame.draw.lines(s, colour, False, trail[a : b + 1, j].tolist(), width)

        # what the dogs perceive: noisy sheep, their GCM and the f_N circle around it
        if observation is not None:
            gcms = observation.gcm[k]
            if self.scenario.perception_noise > 0:
                dot = self._dot
                off = dot.get_width() // 2
                pts = self._px(observation.perceived[k].reshape(-1, 2)) - off
                s.blits([(dot, p) for p in pts.tolist()], doreturn=False)
        else:
            gcms = np.repeat(sheep.mean(axis=0)[None], m, axis=0)
        f_n = max(1, round(self.scenario.f_n * self._scale))
        for j in range(m):
            c = self._pt(gcms[j])
            pygame.draw.circle(s, F_N, c, f_n, 1)
            _draw_plus(s, GCM, c[0], c[1], self._r_dog)

        # sheep, marked when inside the goal
        r2 = self.scenario.goal_radius**2
        inside = ((sheep - self._goal) ** 2).sum(axis=1) <= r2
        rs = self._r_sheep
        pts = (self._px(sheep) - rs).tolist()
        out_s, in_s = self._sprites[SHEEP_OUT], self._sprites[SHEEP_IN]
        s.blits([(in_s if inside[i] else out_s, pts[i]) for i in range(n)], doreturn=False)

        # dogs: route to way-point and target, then the dog in its behaviour's colour
        dog_px = self._px(dogs).tolist()
        rd = self._r_dog
        for j in range(m):
            if behaviour is not None:
                colour = BEHAVIOUR_COLOURS[int(behaviour[j])]
                tgt = self._pt(world.target[k, j])
                way = self._pt(world.waypoint[k, j])
                light = _mix(colour, PADDOCK, 0.45)
                if way != tgt:
                    pygame.draw.lines(s, light, False, [dog_px[j], way, tgt], 1)
                    pygame.draw.rect(
                        s, colour, (way[0] - rd // 2 - 1, way[1] - rd // 2 - 1, rd + 2, rd + 2), 1
                    )
                else:
                    pygame.draw.line(s, light, dog_px[j], tgt, 1)
                _draw_x(s, colour, tgt[0], tgt[1], rd)
            else:
                colour = NEUTRAL
            pygame.draw.circle(s, (0, 0, 0), dog_px[j], rd)
            pygame.draw.circle(s, colour, dog_px[j], rd - 1)
        s.set_clip(None)

        # heads-up: step, behaviour, policy (line 1); success so far (line 2, after noise)
        x, y = pad, pad // 2
        sc = self.scenario
        x = self._blit_text(f"step {int(world.steps[k])}/{sc.max_steps}", TEXT, x, y)
        if behaviour is None:
            x = self._blit_text("start", NEUTRAL, x, y)
        else:
            for j in range(m):
                b = int(behaviour[j])
                x = self._blit_text(BEHAVIOURS[b], BEHAVIOUR_COLOURS[b], x, y)
        if policy_name:
            self._blit_text(f"policy: {policy_name}", TEXT, x, y)
        y += self._line
        x = (
            pad
            + self._text(
                f"noise: actuation {sc.actuation_noise:g}, perception {sc.perception_noise:g}",
                TEXT_DIM,
            ).get_width()
            + self._line
        )
        x = self._blit_text(f"in goal {int(inside.sum())}/{n}", TEXT, x, y)
        if bool(world.success[k]):
            self._blit_text("success", SUCCESS, x, y)
        elif stepped and not bool(world.active[k]):
            self._blit_text("budget spent", FAILURE, x, y)
        else:
            self._blit_text("success: not yet", TEXT_DIM, x, y)
        return _surface_array(s)

    def _blit_text(self, text: str, colour: Colour, x: int, y: int) -> int:
        surf = self._text(text, colour)
        self._surface.blit(surf, (x, y))
        return x + surf.get_width() + self._line

    def close(self) -> None:
        """Release the surfaces (the renderer cannot be used afterwards)."""
        self._text_cache.clear()
        self._trail.clear()
        self._surface = self._background = None  # type: ignore[assignment]


def _draw_x(s: pygame.Surface, colour: Colour, x: int, y: int, r: int) -> None:
    pygame.draw.line(s, colour, (x - r, y - r), (x + r, y + r), 2)
    pygame.draw.line(s, colour, (x - r, y + r), (x + r, y - r), 2)


def _draw_plus(s: pygame.Surface, colour: Colour, x: int, y: int, r: int) -> None:
    pygame.draw.line(s, colour, (x - r, y), (x + r, y), 2)
    pygame.draw.line(s, colour, (x, y - r), (x, y + r), 2)


_RGB_MASKS = (
    (0xFF, 0xFF00, 0xFF0000, 0) if sys.byteorder == "little" else (0xFF0000, 0xFF00, 0xFF, 0)
)


def _rgb_surface(size: tuple[int, int]) -> pygame.Surface:
    """A 24-bit surface whose pixel bytes are R, G, B in row-major order.

    Its memory is then already an (H, W, 3) image (rows are not padded when
    3 W is a multiple of 4, as for every width that is a multiple of 16), so a
    frame is one copy instead of pygame's (W, H) transpose.
    """
    return pygame.Surface(size, 0, 24, _RGB_MASKS)


def _surface_array(surface: pygame.Surface) -> np.ndarray:
    """(H, W, 3) uint8 copy of a surface (pygame's own arrays are (W, H))."""
    w, h = surface.get_size()
    if (
        surface.get_bytesize() == 3
        and surface.get_pitch() == 3 * w
        and surface.get_masks() == _RGB_MASKS
    ):
        view = surface.get_view("0")
        try:
            return np.frombuffer(view, dtype=np.uint8).reshape(h, w, 3).copy()
        finally:
            del view  # unlocks the surface
    data = pygame.image.tobytes(surface, "RGB")
    return np.frombuffer(bytearray(data), dtype=np.uint8).reshape(h, w, 3)


# ---------------------------------------------------------------------- video


class VideoWriter:
    """Frames appended one by one into ``path`` (.mp4 via imageio-ffmpeg, .gif via Pillow).

    Writes to a temporary file beside ``path`` that is renamed on :meth:`close`, so
    an interrupted render leaves nothing behind; :meth:`abort` discards it.  An MP4
    streams every frame straight to ffmpeg (H.264, yuv420p).  A GIF keeps each frame
    as one byte per pixel (quantised to the first frame's palette) until closed,
    because Pillow writes a GIF in one go.
    """

    def __init__(self, path: str | Path, fps: float, *, quality: float = 7.0) -> None:
        self.path = Path(path)
        self.suffix = check_output(self.path)
        self.fps = check_fps(fps, self.suffix)
        self.frames = 0
        self._size: tuple[int, int] | None = None
        self._context = atomic_path(self.path)
        self._tmp = self._context.__enter__()
        self._closed = False
        self._gif: list[Any] = []
        self._palette: Any = None
        self._mp4: Any = None
        if self.suffix == ".mp4":
            import imageio.v2 as iio

            try:
                self._mp4 = iio.get_writer(
                    self._tmp,
                    format="FFMPEG",
                    mode="I",
                    fps=self.fps,
                    codec="libx264",
                    pixelformat="yuv420p",
                    macro_block_size=SIZE_STEP,
                    quality=quality,
                    ffmpeg_log_level="error",
                )
            except BaseException as exc:
                self.abort(exc)
                raise

    def append(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(
                f"frame: expected an (H, W, 3) uint8 array, got {frame.shape} {frame.dtype}"
            )
        h, w = frame.shape[:2]
        if self._size is None:
            check_size((w, h))
            self._size = (w, h)
        elif (w, h) != self._size:
            raise ValueError(
                f"frame: size {w}x{h} differs from the first frame's "
                f"{self._size[0]}x{self._size[1]}"
            )
        if self._mp4 is not None:
            self._mp4.append_data(frame)
        else:
            from PIL import Image

            image = Image.fromarray(frame, "RGB")
            if self._palette is None:
                self._palette = image.quantize(
                    256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
                )
                self._gif.append(self._palette)
            else:
                self._gif.append(image.quantize(palette=self._palette, dither=Image.Dither.NONE))
        self.frames += 1

    def close(self) -> Path:
        """Finish the file and move it into place; returns its path."""
        if self._closed:
            return self.path
        try:
            if self.frames == 0:
                raise ValueError(f"{self.path}: no frames to write")
            if self._mp4 is not None:
                self._mp4.close()
                self._mp4 = None
            else:
                first, *rest = self._gif
                first.save(
                    self._tmp,
                    format="GIF",
                    save_all=True,
                    append_images=rest,
                    duration=max(10, round(1000.0 / self.fps)),
                    loop=0,
                    optimize=False,
                )
                self._gif.clear()
        except BaseException as exc:
            self.abort(exc)
            raise
        self._closed = True
        self._context.__exit__(None, None, None)
        return self.path

    def abort(self, exc: BaseException | None = None) -> None:
        """Discard the temporary file; ``path`` is left as it was."""
        if self._closed:
            return
        self._closed = True
        if self._mp4 is not None:
            with contextlib.suppress(Exception):  # the file is thrown away anyway
                self._mp4.close()
            self._mp4 = None
        self._gif.clear()
        error = exc if exc is not None else RuntimeError("video aborted")
        try:
            self._context.__exit__(type(error), error, error.__traceback__)
        except BaseException as raised:
            if raised is not error:
                raise

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        if exc is None:
            self.close()
        else:
            self.abort(exc)


def write_video(
    frames: Iterable[np.ndarray],
    path: str | Path,
    fps: float = 30.0,
    *,
    hold: float = 0.0,
    quality: float = 7.0,
) -> int:
    """Write (H, W, 3) uint8 frames to ``path`` (.mp4 or .gif, from the extension).

    ``frames`` may be any iterable (a generator is consumed as it goes); ``hold``
    seconds of the last frame are appended so a looping video pauses on the outcome.
    Returns the number of frames written.  Raises :class:`OutputError` for an
    unsupported extension or an unwritable folder; on any error no file is left.
    """
    if not (math.isfinite(hold) and hold >= 0):
        raise ValueError(f"hold: must be >= 0 seconds, got {hold}")
    with VideoWriter(path, fps, quality=quality) as writer:
        last = None
        for frame in frames:
            writer.append(frame)
            last = frame
        if last is not None:
            for _ in range(round(hold * writer.fps)):
                writer.append(last)
        return writer.frames


# ---------------------------------------------------------------------- episodes


def _policy_name(policy: Any) -> str:
    return str(getattr(policy, "name", type(policy).__name__))


def _as_policy(policy: Policy | str) -> Policy:
    if isinstance(policy, str):
        from policies import get_policy

        return get_policy(policy)
    return policy


def episode_frames(
    scenario: Scenario,
    policies: Sequence[Policy],
    seed: int,
    *,
    size: Sequence[int] = (640, 640),
    every: int = 1,
    results: list[list[EpisodeMetrics]] | None = None,
    progress: bool = False,
) -> Iterator[np.ndarray]:
    """Run one episode per policy (same seed) and yield frames, side by side if several.

    A frame is drawn before the first step, after every ``every``-th step and after
    the last; an episode that ends first holds its last frame.  Each world is stepped
    exactly as :func:`shepherd2d.runner.run_world` does, so metrics are unchanged.
    When the generator is exhausted, ``results`` (if given) receives the metrics.
    """
    from tqdm import tqdm

    if int(every) != every or every < 1:
        raise ValueError(f"every: must be a whole number >= 1, got {every}")
    every = int(every)
    size = check_size(size)
    worlds = [World(scenario, [int(seed)]) for _ in policies]
    renderers = [Renderer(scenario, size=size) for _ in policies]
    names = [_policy_name(p) for p in policies]
    bar = tqdm(
        total=scenario.max_steps, disable=not progress, unit="step", leave=False, desc="render"
    )
    try:
        last = []
        for renderer, world, name in zip(renderers, worlds, names, strict=True):
            world.observe()  # what run_world computes first anyway (cached for step 0)
            last.append(renderer.frame(world, 0, name))
        yield last[0] if len(last) == 1 else np.hstack(last)
        t = 0
        while not all(w.done for w in worlds):
            for i, (world, policy) in enumerate(zip(worlds, policies, strict=True)):
                if world.done:
                    continue
                world.step(policy(world.observe()))
                if world.done:  # its final state, held from now on
                    last[i] = renderers[i].frame(world, 0, names[i])
            t += 1
            bar.update(1)
            finished = all(w.done for w in worlds)
            if finished or t % every == 0:
                for i, world in enumerate(worlds):
                    if not world.done:
                        last[i] = renderers[i].frame(world, 0, names[i])
                yield last[0] if len(last) == 1 else np.hstack(last)
    finally:
        bar.close()
        for r in renderers:
            r.close()
    if results is not None:
        results.append([w.metrics()[0] for w in worlds])


def render_episode(
    scenario: Scenario,
    policy: Policy | str,
    seed: int,
    out: str | Path,
    fps: float = 30.0,
    size: Sequence[int] = (640, 640),
    every: int = 1,
    compare: Policy | str | None = None,
    progress: bool = True,
    *,
    hold: float = 0.0,
) -> list[EpisodeMetrics]:
    """Render one seeded episode of ``policy`` to ``out`` (.mp4 or .gif).

    With ``compare`` (a second policy) both run on the same seed and are drawn side
    by side, ``policy`` on the left; ``size`` is the size of one panel.  Returns the
    metrics, one per policy, identical to :func:`shepherd2d.runner.run_episodes`.
    Everything is validated before the simulation starts.
    """
    suffix = check_output(out)
    check_fps(fps, suffix)
    size = check_size(size)
    if int(every) != every or every < 1:
        raise ValueError(f"every: must be a whole number >= 1, got {every}")
    if not (math.isfinite(hold) and hold >= 0):
        raise ValueError(f"hold: must be >= 0 seconds, got {hold}")
    policies = [_as_policy(policy)] + ([] if compare is None else [_as_policy(compare)])
    check_size((size[0] * len(policies), size[1]))
    results: list[list[EpisodeMetrics]] = []
    frames = episode_frames(
        scenario, policies, seed, size=size, every=int(every), results=results, progress=progress
    )
    write_video(frames, out, fps, hold=hold)
    return results[0]
