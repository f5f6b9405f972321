"""Drawing one frame of a :class:`World` onto an off-screen surface, layer by layer.

The renderer only reads the world (it never calls ``world.observe()`` or touches
its RNG), so a rendered episode has exactly the metrics of the same episode run
without rendering.  Each layer has its own ``draw_*`` method; :meth:`Renderer.frame`
composes them in a fixed order (later layers cover earlier ones).
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import pygame

from ..observation import BEHAVIOURS
from ..obstacles import CircleObstacle, Obstacle
from ..route import RouteField
from ..scenario import Scenario
from ..world import World
from .colours import (
    BEHAVIOUR_COLOURS,
    DOG_COLOURS,
    DOG_EDGE,
    F_N,
    FAILURE,
    FRAME_BG,
    GCM,
    GOAL_EDGE,
    GOAL_FILL,
    NEUTRAL,
    OBSTACLE_EDGE,
    OBSTACLE_FILL,
    PADDOCK,
    PENDING_EDGE,
    PERCEIVED,
    PREVIEW,
    ROUTE,
    SHEEP_EDGE,
    SHEEP_IN,
    SHEEP_OUT,
    SUCCESS,
    TEXT,
    TEXT_DIM,
    TRAIL,
    WALL,
    Colour,
    mix,
)
from .glyphs import disc_sprite, draw_plus, draw_x
from .legend import layout_legend, legend_items
from .sprites import SpriteSet
from .surfaces import rgb_surface, surface_array
from .video import check_size

TRAIL_LENGTH = 60
"""Dog positions kept for the trail (one per ``frame()`` call)."""
TRAIL_CHUNKS = 4
"""The trail fades from the paddock colour in this many steps, oldest first."""
TEXT_CACHE_SIZE = 512
"""Rendered labels kept; the step counter makes new ones every frame."""
ROUTE_HOPS = 64
"""Most way-points the drawn route follows (a partial route may end in a loop)."""


def dog_colour(j: int) -> Colour:
    """Dog j's own colour (several dogs)."""
    return DOG_COLOURS[j % len(DOG_COLOURS)]


@dataclass(frozen=True)
class Snapshot:
    """What one frame shows of episode ``episode`` of ``world``, read once for all layers."""

    world: World
    episode: int
    sheep: np.ndarray
    """(N, 2) sheep positions, metres."""
    dogs: np.ndarray
    """(M, 2) dog positions, metres."""
    behaviour: np.ndarray | None
    """(M,) behaviour codes of the last step; None before the first step."""
    inside: np.ndarray
    """(N,) bool: the sheep within the goal radius."""

    @property
    def stepped(self) -> bool:
        return self.behaviour is not None


class Renderer:
    """Draws one episode of a :class:`World` into ``(H, W, 3)`` uint8 frames.

    The static part (paddock, goal, obstacles, walls, noise levels, legend) is drawn
    once into a background surface and blitted every frame; it is redrawn only when
    the world's obstacles change (an obstacle dropping in mid-episode).

    ``route=True`` adds the optional layer :meth:`draw_route` (the flock's route to the
    goal); it is off by default, so videos stay as they were.
    """

    def __init__(
        self, scenario: Scenario, size: Sequence[int] = (640, 640), *, route: bool = False
    ) -> None:
        self.scenario = scenario
        self.route = bool(route)
        self.size = self.width, self.height = check_size(size)
        pygame.font.init()
        w, h = self.size
        short = min(w, h)
        self._font = pygame.font.Font(None, max(10, min(26, round(short / 28))))
        self._line = self._font.get_linesize()
        self._pad = max(2, round(short / 80))
        self._surface = rgb_surface(self.size)
        self._background = rgb_surface(self.size)
        self._text_cache: dict[tuple[str, Colour], pygame.Surface] = {}
        self._trail: deque[np.ndarray] = deque(maxlen=TRAIL_LENGTH)
        self._trail_key: tuple[int, int] | None = None
        self._trail_t = 0
        self._bg_key: tuple[int, ...] | None = None
        self._legend = legend_items(self._line, scenario.perception_noise > 0)
        legend_lines = layout_legend(self._legend, self._font, self._line, self._pad, w)
        # layout, top to bottom: two lines of heads-up text, the paddock, the legend
        hud_h = 2 * self._line + self._pad
        legend_h = len(legend_lines) * self._line + self._pad
        self._hud_h = hud_h
        side = max(8, min(w - 2 * self._pad, h - hud_h - legend_h - 2 * self._pad))
        self._side = side
        self._ox = (w - side) // 2
        self._oy = hud_h + self._pad + (h - hud_h - legend_h - 2 * self._pad - side) // 2
        self._legend_y = h - legend_h + self._pad // 2
        self._legend_lines = legend_lines
        self._scale = side / scenario.paddock_size
        model = scenario.model
        # never smaller than a few pixels, however large the paddock
        self._r_sheep = max(2, round(model.sheep_radius * self._scale), round(short / 150))
        self._r_dog = max(3, round(model.dog_radius * self._scale), round(short / 100))
        self._sprites = {
            colour: disc_sprite(self._r_sheep, colour, SHEEP_EDGE)
            for colour in (SHEEP_OUT, SHEEP_IN)
        }
        self._dot = disc_sprite(max(1, self._r_sheep // 2), PERCEIVED, None)
        # sprite 0 outside the goal, 1 inside: indexed by the snapshot's ``inside``
        self._sheep_set = SpriteSet([self._sprites[SHEEP_OUT], self._sprites[SHEEP_IN]])
        self._dot_set = SpriteSet([self._dot])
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

    def to_pixel(self, xy: Sequence[float]) -> tuple[int, int]:
        """The pixel (column, row) of frame coordinates where the world point ``xy`` is drawn."""
        return self._pt(xy)

    def to_world(self, pixel: Sequence[float]) -> tuple[float, float]:
        """The world point (m, y up) drawn at pixel ``(column, row)`` of a frame: the inverse
        of :meth:`to_pixel` (``to_pixel(to_world(p)) == p``).  Pixels off the paddock give
        points outside ``[0, L]^2``."""
        px, py = float(pixel[0]), float(pixel[1])
        x = (px - self._ox) / self._scale
        y = self.scenario.paddock_size - (py - self._oy) / self._scale
        return x, y

    def set_scenario(self, scenario: Scenario) -> None:
        """Show ``scenario``'s noise levels from the next frame on (a live change of the
        noise); its paddock, goal and flock must be those the renderer was made for."""
        old = self.scenario
        same = (
            scenario.paddock_size == old.paddock_size
            and scenario.goal == old.goal
            and scenario.goal_radius == old.goal_radius
            and scenario.n_sheep == old.n_sheep
            and scenario.n_dogs == old.n_dogs
            and scenario.model == old.model
            and (scenario.perception_noise > 0) == (old.perception_noise > 0)
        )
        if not same:
            raise ValueError("set_scenario: only the noise levels of the scenario may change")
        self.scenario = scenario
        self._bg_key = None  # the noise levels are part of the background

    def _paddock_rect(self) -> pygame.Rect:
        return pygame.Rect(self._ox, self._oy, self._side + 1, self._side + 1)

    @contextlib.contextmanager
    def _in_paddock(self, s: pygame.Surface) -> Iterator[None]:
        """Clip drawing on ``s`` to the paddock (a sheep or dog on the wall is cut off)."""
        previous = s.get_clip()
        s.set_clip(self._paddock_rect())
        try:
            yield
        finally:
            s.set_clip(previous)

    def _text(self, text: str, colour: Colour = TEXT, bg: Colour = FRAME_BG) -> pygame.Surface:
        key = (text, colour)
        surf = self._text_cache.get(key)
        if surf is None:
            if len(self._text_cache) > TEXT_CACHE_SIZE:
                self._text_cache.clear()
            surf = self._font.render(text, True, colour, bg)
            self._text_cache[key] = surf
        return surf

    def _blit_text(self, s: pygame.Surface, text: str, colour: Colour, x: int, y: int) -> int:
        """Draw ``text`` at ``(x, y)``; returns the x where the next item starts."""
        surf = self._text(text, colour)
        s.blit(surf, (x, y))
        return x + surf.get_width() + self._line

    def _noise_text(self) -> str:
        sc = self.scenario
        return f"noise: actuation {sc.actuation_noise:g}, perception {sc.perception_noise:g}"

    def snapshot(self, world: World, episode: int = 0) -> Snapshot:
        """Read what a frame of episode ``episode`` of ``world`` shows (the world is untouched)."""
        k = int(episode)
        n = world.n_sheep
        pos = world.pos[k]
        sheep, dogs = pos[:n], pos[n:]
        behaviour = world.last_behaviour[k] if int(world.steps[k]) > 0 else None
        inside = ((sheep - self._goal) ** 2).sum(axis=1) <= self.scenario.goal_radius**2
        return Snapshot(world, k, sheep, dogs, behaviour, inside)

    # -------------------------------------------------------------- static layers

    def draw_paddock(self, s: pygame.Surface) -> None:
        """The frame's background and the paddock's ground."""
        s.fill(FRAME_BG)
        s.fill(PADDOCK, self._paddock_rect())

    def draw_goal(self, s: pygame.Surface) -> None:
        """The goal disc with its edge."""
        centre = self._pt(self.scenario.goal)
        radius = max(1, round(self.scenario.goal_radius * self._scale))
        with self._in_paddock(s):
            pygame.draw.circle(s, GOAL_FILL, centre, radius)
            pygame.draw.circle(s, GOAL_EDGE, centre, radius, max(1, self._r_sheep // 2))

    def draw_obstacles(self, s: pygame.Surface, present: Sequence[Obstacle]) -> None:
        """The ``present`` obstacles filled; the scenario's others (yet to drop in) outlined."""
        present_ids = {id(o) for o in present}
        with self._in_paddock(s):
            for obstacle in self.scenario.obstacles:
                if id(obstacle) not in present_ids:
                    self._draw_obstacle(s, obstacle, None, PENDING_EDGE)
            for obstacle in present:
                self._draw_obstacle(s, obstacle, OBSTACLE_FILL, OBSTACLE_EDGE)

    def _draw_obstacle(
        self, s: pygame.Surface, obstacle: Obstacle, fill: Colour | None, edge: Colour
    ) -> None:
        width = max(1, round(self._side / 320))
        if isinstance(obstacle, CircleObstacle):
            centre = self._pt(obstacle.center)
            radius = max(1, round(obstacle.radius * self._scale))
            if fill is not None:
                pygame.draw.circle(s, fill, centre, radius)
            pygame.draw.circle(s, edge, centre, radius, width)
        else:
            pts = [tuple(p) for p in self._px(np.asarray(obstacle.points)).tolist()]
            if fill is not None:
                pygame.draw.polygon(s, fill, pts)
            pygame.draw.polygon(s, edge, pts, width)

    def draw_walls(self, s: pygame.Surface) -> None:
        """The fence just outside the paddock."""
        wall = max(2, round(self._side / 160))
        pygame.draw.rect(s, WALL, self._paddock_rect().inflate(2 * wall, 2 * wall), wall)

    def draw_noise_levels(self, s: pygame.Surface) -> None:
        """The scenario's noise levels: the start of the second heads-up line."""
        s.blit(self._text(self._noise_text(), TEXT_DIM), (self._pad, self._pad // 2 + self._line))

    def draw_legend(self, s: pygame.Surface) -> None:
        """The symbols and their labels under the paddock."""
        for line_no, line in enumerate(self._legend_lines):
            y = self._legend_y + line_no * self._line
            for i, x in line:
                label, draw = self._legend[i]
                draw(s, x + self._line // 2, y + self._line // 2)
                s.blit(self._text(label, TEXT_DIM), (x + self._line, y))

    def _draw_background(self, present: Sequence[Obstacle]) -> None:
        bg = self._background
        self.draw_paddock(bg)
        self.draw_goal(bg)
        self.draw_obstacles(bg, present)
        self.draw_walls(bg)
        self.draw_noise_levels(bg)
        self.draw_legend(bg)

    def _sync_background(self, world: World) -> None:
        key = tuple(id(o) for o in world.obstacles)
        if key != self._bg_key:
            self._draw_background(world.obstacles)
            self._bg_key = key

    # -------------------------------------------------------------- moving layers

    def _record_trail(self, view: Snapshot) -> None:
        """Add the dogs' positions to the trail: one point per frame, reset per episode."""
        world = view.world
        key = (id(world), view.episode)
        if key != self._trail_key or world.t < self._trail_t:
            self._trail.clear()
        self._trail_key = key
        self._trail_t = world.t
        self._trail.append(view.dogs.copy())

    def draw_trail(self, s: pygame.Surface) -> None:
        """Where the dogs have been (the recorded frames), fading out towards the oldest."""
        if len(self._trail) <= 1:
            return
        trail = self._px(np.asarray(self._trail))  # (T, M, 2)
        count = len(trail)
        edges = np.linspace(0, count - 1, TRAIL_CHUNKS + 1).round().astype(int)
        width = max(1, self._r_dog // 3)
        several = trail.shape[1] > 1
        with self._in_paddock(s):
            for j in range(trail.shape[1]):
                ink = dog_colour(j) if several else TRAIL
                for c in range(TRAIL_CHUNKS):
                    a, b = edges[c], edges[c + 1]
                    if b <= a:
                        continue
                    colour = mix(PADDOCK, ink, (c + 1) / TRAIL_CHUNKS)
                    pygame.draw.lines(s, colour, False, trail[a : b + 1, j].tolist(), width)

    def draw_route(self, s: pygame.Surface, view: Snapshot) -> None:
        """The flock's route (optional layer): from the flock's centre of mass, cell by cell
        along the way-points of :attr:`World.route` to the goal, drawn faintly.

        Nothing without a route (no obstacles, or ``route = false``): the flock then heads
        straight for the goal.  A cut-off flock's partial route ends where it ends.
        """
        points = self.route_points(view.world.route, view.sheep.mean(axis=0))
        if len(points) < 2:
            return
        pts = self._px(np.asarray(points)).tolist()
        colour = mix(ROUTE, PADDOCK, 0.5)
        width = max(1, self._r_sheep // 2)
        with self._in_paddock(s):
            pygame.draw.lines(s, colour, False, pts, width)
            for p in pts[1:-1]:
                pygame.draw.circle(s, colour, p, width + 1)

    def route_points(self, route: RouteField, start: Sequence[float]) -> list[np.ndarray]:
        """The polyline a flock at ``start`` follows: ``start``, then the way-point of the
        cell it is in, that point's cell's way-point, ... up to the goal (or a repeated cell,
        or :data:`ROUTE_HOPS` points).  Empty without a route."""
        n = int(route.cells)
        if n == 0:
            return []
        goal = self._goal
        p = np.asarray(start, dtype=float)
        points = [p]
        seen: set[int] = set()
        for _ in range(ROUTE_HOPS):
            i = min(n - 1, max(0, int(p[0] / route.cell)))
            j = min(n - 1, max(0, int(p[1] / route.cell)))
            u = j * n + i
            if u in seen:
                break
            seen.add(u)
            w = np.asarray(route.waypoint[u], dtype=float)
            if np.allclose(w, p):
                break
            points.append(w)
            if np.allclose(w, goal):
                break
            p = w
        return points

    def draw_preview(self, s: pygame.Surface, obstacle: Obstacle) -> None:
        """The outline of an obstacle about to be dropped (the live window's cursor)."""
        with self._in_paddock(s):
            self._draw_obstacle(s, obstacle, None, PREVIEW)

    def draw_perception(self, s: pygame.Surface, view: Snapshot) -> None:
        """What the dogs perceive: noisy sheep, their GCM and the f_N circle around it.

        Before the first observation the true GCM stands in for the perceived one.
        """
        observation = view.world.last_observation
        m = len(view.dogs)
        with self._in_paddock(s):
            if observation is not None:
                gcms = observation.gcm[view.episode]
                if self.scenario.perception_noise > 0:
                    dot = self._dot
                    off = dot.get_width() // 2
                    pts = self._px(observation.perceived[view.episode].reshape(-1, 2)) - off
                    self._dot_set.draw(s, pts)
            else:
                gcms = np.repeat(view.sheep.mean(axis=0)[None], m, axis=0)
            f_n = max(1, round(self.scenario.f_n * self._scale))
            for j in range(m):
                c = self._pt(gcms[j])
                pygame.draw.circle(s, F_N, c, f_n, 1)
                draw_plus(s, GCM, c[0], c[1], self._r_dog)

    def draw_sheep(self, s: pygame.Surface, view: Snapshot) -> None:
        """The sheep, filled green when inside the goal; a sheep covers those before it.

        One sprite per sheep, blitted for a small flock; a large one's are written
        straight into the pixels, the same frame (:mod:`.sprites`).
        """
        corners = self._px(view.sheep) - self._r_sheep
        with self._in_paddock(s):
            self._sheep_set.draw(s, corners, np.asarray(view.inside, dtype=bool))

    def draw_dogs(self, s: pygame.Surface, view: Snapshot) -> None:
        """Each dog's route to its way-point and target, then the dog in its behaviour's colour.

        Several dogs: each has its own colour (:data:`DOG_COLOURS`) for a ring round it, its
        route and its target, so whose target is whose stays readable.  Before the first
        step there is no behaviour: the dogs are grey and have no route.
        """
        world, k, behaviour = view.world, view.episode, view.behaviour
        dog_px = self._px(view.dogs).tolist()
        rd = self._r_dog
        several = len(dog_px) > 1
        with self._in_paddock(s):
            for j in range(len(dog_px)):
                if behaviour is not None:
                    colour = BEHAVIOUR_COLOURS[int(behaviour[j])]
                    ink = dog_colour(j) if several else colour
                    tgt = self._pt(world.target[k, j])
                    way = self._pt(world.waypoint[k, j])
                    light = mix(ink, PADDOCK, 0.45)
                    if way != tgt:
                        pygame.draw.lines(s, light, False, [dog_px[j], way, tgt], 1)
                        square = (way[0] - rd // 2 - 1, way[1] - rd // 2 - 1, rd + 2, rd + 2)
                        pygame.draw.rect(s, ink, square, 1)
                    else:
                        pygame.draw.line(s, light, dog_px[j], tgt, 1)
                    draw_x(s, ink, tgt[0], tgt[1], rd)
                else:
                    colour = NEUTRAL
                if several:
                    pygame.draw.circle(s, dog_colour(j), dog_px[j], rd + max(2, rd // 2))
                pygame.draw.circle(s, DOG_EDGE, dog_px[j], rd)
                pygame.draw.circle(s, colour, dog_px[j], rd - 1)

    def draw_hud(self, s: pygame.Surface, view: Snapshot, policy_name: str = "") -> None:
        """Heads-up text: step, behaviours, policy (line 1); in goal and outcome (line 2).

        Line 2 continues after the noise levels, which the background holds.
        """
        world, k, sc = view.world, view.episode, self.scenario
        pad = self._pad
        x, y = pad, pad // 2
        x = self._blit_text(s, f"step {int(world.steps[k])}/{sc.max_steps}", TEXT, x, y)
        if view.behaviour is None:
            x = self._blit_text(s, "start", NEUTRAL, x, y)
        else:
            several = len(view.behaviour) > 1
            for j, code in enumerate(view.behaviour):
                b = int(code)
                if several:
                    x = self._blit_text(s, f"dog {j + 1}", dog_colour(j), x, y)
                x = self._blit_text(s, BEHAVIOURS[b], BEHAVIOUR_COLOURS[b], x, y)
        if policy_name:
            self._blit_text(s, f"policy: {policy_name}", TEXT, x, y)
        y += self._line
        x = pad + self._text(self._noise_text(), TEXT_DIM).get_width() + self._line
        x = self._blit_text(s, f"in goal {int(view.inside.sum())}/{len(view.sheep)}", TEXT, x, y)
        if bool(world.success[k]):
            self._blit_text(s, "success", SUCCESS, x, y)
        elif view.stepped and not bool(world.active[k]):
            self._blit_text(s, "budget spent", FAILURE, x, y)
        else:
            self._blit_text(s, "success: not yet", TEXT_DIM, x, y)

    # -------------------------------------------------------------- frame

    def draw(
        self, world: World, episode: int = 0, policy_name: str = "", *, record: bool = True
    ) -> pygame.Surface:
        """Draw episode ``episode`` of ``world`` as it is now onto the renderer's own surface
        and return it (valid until the next call; the live window blits it).

        With ``record`` (the default) the call adds one point to the dogs' trail.
        """
        view = self.snapshot(world, episode)
        self._sync_background(world)
        s = self._surface
        s.blit(self._background, (0, 0))
        if record:
            self._record_trail(view)
        self.draw_trail(s)
        if self.route:
            self.draw_route(s, view)
        self.draw_perception(s, view)
        self.draw_sheep(s, view)
        self.draw_dogs(s, view)
        self.draw_hud(s, view, policy_name)
        return s

    def frame(self, world: World, episode: int = 0, policy_name: str = "") -> np.ndarray:
        """Draw episode ``episode`` of ``world`` as it is now; returns an (H, W, 3) uint8 array.

        Each call also adds one point to the dogs' trail.
        """
        return surface_array(self.draw(world, episode, policy_name))

    def close(self) -> None:
        """Release the surfaces (the renderer cannot be used afterwards)."""
        self._text_cache.clear()
        self._trail.clear()
        self._surface = self._background = None  # type: ignore[assignment]
