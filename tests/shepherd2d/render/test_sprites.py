"""Large flocks: the sprites written straight into the pixels make the frame the blits made.

The renderer used to blit every sheep (and every perceived sheep) with a per-sheep
``Surface.blits`` sequence; ``legacy_draw_sheep`` and ``legacy_draw_perception`` below
are that code, verbatim.  A small flock still goes through ``blits`` (``fblits``), a
large one through the compiled pixel writer of :mod:`shepherd2d.render.sprites`; both
are checked against the old drawing, pixel for pixel.
"""

from __future__ import annotations

import types

import numpy as np
import pygame
import pytest

from policies import StrombomPolicy
from shepherd2d.render import Renderer, sprites
from shepherd2d.render.colours import F_N, GCM, SHEEP_EDGE, SHEEP_IN, SHEEP_OUT
from shepherd2d.render.glyphs import disc_sprite, draw_plus
from shepherd2d.render.renderer import Snapshot
from shepherd2d.render.sprites import STAMP_MIN, SpriteSet
from shepherd2d.render.surfaces import rgb_surface, surface_array
from shepherd2d.scenario import debie2021
from shepherd2d.world import World

# ---------------------------------------------------------------------- the old drawing


def legacy_draw_sheep(self: Renderer, s: pygame.Surface, view: Snapshot) -> None:
    """The sheep, filled green when inside the goal."""
    rs = self._r_sheep
    pts = (self._px(view.sheep) - rs).tolist()
    out_s, in_s = self._sprites[SHEEP_OUT], self._sprites[SHEEP_IN]
    inside = view.inside
    with self._in_paddock(s):
        s.blits([(in_s if inside[i] else out_s, pts[i]) for i in range(len(pts))], doreturn=False)


def legacy_draw_perception(self: Renderer, s: pygame.Surface, view: Snapshot) -> None:
    """What the dogs perceive: noisy sheep, their GCM and the f_N circle around it."""
    observation = view.world.last_observation
    m = len(view.dogs)
    with self._in_paddock(s):
        if observation is not None:
            gcms = observation.gcm[view.episode]
            if self.scenario.perception_noise > 0:
                dot = self._dot
                off = dot.get_width() // 2
                pts = self._px(observation.perceived[view.episode].reshape(-1, 2)) - off
                s.blits([(dot, p) for p in pts.tolist()], doreturn=False)
        else:
            gcms = np.repeat(view.sheep.mean(axis=0)[None], m, axis=0)
        f_n = max(1, round(self.scenario.f_n * self._scale))
        for j in range(m):
            c = self._pt(gcms[j])
            pygame.draw.circle(s, F_N, c, f_n, 1)
            draw_plus(s, GCM, c[0], c[1], self._r_dog)


def legacy_renderer(scenario, size) -> Renderer:
    renderer = Renderer(scenario, size=size)
    renderer.draw_sheep = types.MethodType(legacy_draw_sheep, renderer)  # type: ignore[method-assign]
    renderer.draw_perception = types.MethodType(legacy_draw_perception, renderer)  # type: ignore[method-assign]
    return renderer


def large_scenario(n: int):
    base = debie2021().with_paddock(2000.0)
    return base.replace(
        n_sheep=n, goal_radius=max(base.goal_radius, 2.0 * base.model.f_n(n)), max_steps=10_000
    )


def frames_both_ways(scenario, size, steps: int, every: int, seed: int = 1):
    """The frames of one episode drawn by today's renderer and by the old drawing."""
    world = World(scenario, [seed])
    new, old = Renderer(scenario, size=size), legacy_renderer(scenario, size)
    policy = StrombomPolicy()
    pairs = [(new.frame(world, 0, "strombom"), old.frame(world, 0, "strombom"))]
    for t in range(steps):
        world.step(policy(world.observe()))
        if (t + 1) % every == 0:
            pairs.append((new.frame(world, 0, "strombom"), old.frame(world, 0, "strombom")))
    return pairs


# ---------------------------------------------------------------------- small flocks


@pytest.mark.parametrize(
    ("scenario", "size"),
    [
        (debie2021(), (640, 640)),
        (debie2021().replace(perception_noise=0.5, actuation_noise=0.3), (640, 640)),
        (debie2021().replace(perception_noise=0.5), (256, 160)),
    ],
)
def test_small_flock_frames_are_unchanged(scenario, size):
    """N = 20: every frame of an episode is the old drawing's, pixel for pixel."""
    assert scenario.n_sheep < STAMP_MIN
    for new, old in frames_both_ways(scenario, size, steps=30, every=10):
        assert np.array_equal(new, old)


def test_small_flock_is_blitted_not_written(monkeypatch):
    """Below STAMP_MIN the compiled pixel writer is not even called."""

    def refuse(*args):
        raise AssertionError("the pixel writer drew a small flock")

    monkeypatch.setattr(sprites, "_stamp", refuse)
    scenario = debie2021().replace(perception_noise=0.5)
    world = World(scenario, [0])
    world.step(StrombomPolicy()(world.observe()))
    Renderer(scenario, size=(320, 320)).frame(world, 0, "strombom")


# ---------------------------------------------------------------------- the sprite writer


def scattered_view(renderer: Renderer, world: World, n: int, seed: int) -> Snapshot:
    """``n`` sheep in clumps (many overlaps), some beyond every wall (clipped), half of
    them marked inside the goal at random."""
    rng = np.random.default_rng(seed)
    side = renderer.scenario.paddock_size
    centres = rng.uniform(-0.05 * side, 1.05 * side, size=(12, 2))
    centres[:4] = [(0, 0.5 * side), (side, 0.3 * side), (0.6 * side, 0), (0.4 * side, side)]
    sheep = centres[rng.integers(0, len(centres), n)] + rng.normal(0, 0.02 * side, (n, 2))
    inside = rng.random(n) < 0.5
    return Snapshot(world, 0, sheep, world.dogs[0], None, inside)


@pytest.mark.parametrize(
    ("paddock", "size"), [(None, (640, 640)), (None, (160, 160)), (2000.0, (256, 160))]
)
def test_written_sheep_are_the_blitted_sheep(paddock, size):
    """Overlapping, clipped, two-coloured sheep: the writer and the blits agree."""
    scenario = debie2021() if paddock is None else debie2021().with_paddock(paddock)
    world = World(scenario, [0])
    renderer = Renderer(scenario, size=size)
    for n, seed in ((STAMP_MIN, 0), (3000, 1), (40, 2)):
        view = scattered_view(renderer, world, n, seed)
        out = []
        for draw in ("legacy", "written", "blitted", "default"):
            s = rgb_surface(renderer.size)
            s.blit(renderer._background, (0, 0))
            if draw == "legacy":
                legacy_draw_sheep(renderer, s, view)
            elif draw == "default":
                renderer.draw_sheep(s, view)
            else:
                corners = renderer._px(view.sheep) - renderer._r_sheep
                with renderer._in_paddock(s):
                    renderer._sheep_set.draw(s, corners, view.inside, stamp=draw == "written")
            assert not s.get_locked()
            out.append(surface_array(s))
        for other in out[1:]:
            assert np.array_equal(out[0], other), (n, seed)


@pytest.mark.parametrize("radius", [1, 2, 3, 5, 8])
def test_writer_matches_blits_for_any_sprite(radius):
    """Other sprite sizes, with and without an edge, at and beyond every border of a
    clip rectangle."""
    rng = np.random.default_rng(radius)
    sprite_set = SpriteSet(
        [disc_sprite(radius, (250, 10, 10), (0, 0, 90)), disc_sprite(radius, (5, 200, 5), None)]
    )
    corners = rng.integers(-3 * radius, 96 + radius, size=(700, 2))
    which = rng.integers(0, 2, size=700)
    frames = []
    for stamp in (True, False):
        s = rgb_surface((96, 80))
        s.fill((20, 30, 40))
        s.set_clip(pygame.Rect(7, 5, 70, 60))
        sprite_set.draw(s, corners, which, stamp=stamp)
        frames.append(surface_array(s))
    assert np.array_equal(frames[0], frames[1])


def test_surfaces_of_other_formats_are_blitted():
    """A 32-bit surface (not the renderer's RGB memory) falls back to the blits."""
    sprite_set = SpriteSet([disc_sprite(3, SHEEP_OUT, SHEEP_EDGE)])
    corners = np.random.default_rng(0).integers(-4, 60, size=(STAMP_MIN + 10, 2))
    frames = []
    for surface in (pygame.Surface((64, 64), 0, 32), rgb_surface((64, 64))):
        surface.fill((9, 9, 9))
        sprite_set.draw(surface, corners)
        frames.append(surface_array(surface))
    assert np.array_equal(frames[0], frames[1])


def test_sprite_set_refuses_translucent_sprites_and_bad_indices():
    translucent = pygame.Surface((5, 5), pygame.SRCALPHA, 32)
    with pytest.raises(ValueError, match="opaque"):
        SpriteSet([translucent])
    with pytest.raises(ValueError, match="no sprites"):
        SpriteSet([])
    sprite_set = SpriteSet([disc_sprite(2, SHEEP_OUT, SHEEP_EDGE)])
    s = rgb_surface((32, 32))
    with pytest.raises(ValueError, match="range"):
        sprite_set.draw(s, np.zeros((3, 2), dtype=int), np.array([0, 1, 0]))
    with pytest.raises(ValueError, match="one sprite index"):
        sprite_set.draw(s, np.zeros((3, 2), dtype=int), np.array([0, 0]))
    sprite_set.draw(s, np.zeros((0, 2), dtype=int))  # nothing to draw


# ---------------------------------------------------------------------- colours


def test_inside_and_outside_colours():
    """Sheep on a grid (no overlaps), every third one inside: each sprite is drawn whole,
    filled in the colour of its side of the goal edge, on both paths."""
    scenario = debie2021()
    world = World(scenario, [0])
    renderer = Renderer(scenario, size=(640, 640))
    g = np.linspace(20.0, 480.0, 24)
    sheep = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)  # 576 sheep, 19 m apart
    inside = np.arange(len(sheep)) % 3 == 0
    view = Snapshot(world, 0, sheep, world.dogs[0], None, inside)
    sprite = renderer._sprites[SHEEP_IN]
    fill_px = int(np.all(surface_array(sprite) == SHEEP_IN, axis=-1).sum())
    edge_px = int(np.all(surface_array(sprite) == SHEEP_EDGE, axis=-1).sum())
    assert len(sheep) >= STAMP_MIN
    for stamp in (True, False):
        s = rgb_surface(renderer.size)
        renderer.draw_paddock(s)  # no goal, no legend: only the sheep have these colours
        corners = renderer._px(view.sheep) - renderer._r_sheep
        with renderer._in_paddock(s):
            renderer._sheep_set.draw(s, corners, view.inside, stamp=stamp)
        frame = surface_array(s)
        centres = renderer._px(sheep)
        colours = frame[centres[:, 1], centres[:, 0]]
        assert np.all(colours[inside] == SHEEP_IN)
        assert np.all(colours[~inside] == SHEEP_OUT)
        counts = {c: int(np.all(frame == c, axis=-1).sum()) for c in (SHEEP_IN, SHEEP_EDGE)}
        assert counts[SHEEP_IN] == fill_px * int(inside.sum())
        assert counts[SHEEP_EDGE] == edge_px * len(sheep)


# ---------------------------------------------------------------------- 10,000 sheep


@pytest.fixture(scope="module")
def big_world():
    scenario = large_scenario(10_000).replace(perception_noise=0.5)
    world = World(scenario, [0])
    policy = StrombomPolicy()
    for _ in range(3):
        world.step(policy(world.observe()))
    return scenario, world


@pytest.mark.slow  # 1.3-1.9 s: make test-fast stays under 2 minutes (CI runs every test)
def test_ten_thousand_sheep_frame(big_world):
    """A whole frame of 10,000 sheep (and their perceived dots) is the old drawing's;
    every sheep shows at its centre (in a sheep colour), inside ones in green."""
    scenario, world = big_world
    new, old = Renderer(scenario, size=(640, 640)), legacy_renderer(scenario, (640, 640))
    frame = new.frame(world, 0, "strombom")
    assert frame.shape == (640, 640, 3) and frame.dtype == np.uint8
    assert np.array_equal(frame, old.frame(world, 0, "strombom"))

    view = new.snapshot(world, 0)
    assert 0 < view.inside.sum() < len(view.sheep)  # both colours are on show
    s = rgb_surface(new.size)
    new.draw_paddock(s)
    new.draw_sheep(s, view)
    layer = surface_array(s)
    centres = new._px(view.sheep)
    colours = layer[centres[:, 1], centres[:, 0]]
    is_sheep = np.zeros(len(colours), dtype=bool)
    for c in (SHEEP_IN, SHEEP_OUT, SHEEP_EDGE):
        is_sheep |= np.all(colours == c, axis=-1)
    assert is_sheep.all()
    # the last sheep drawn lies on top: its centre has its own fill colour
    last = -1
    expected = SHEEP_IN if view.inside[last] else SHEEP_OUT
    assert tuple(colours[last]) == expected


@pytest.mark.slow  # 1.3-1.9 s: make test-fast stays under 2 minutes (CI runs every test)
def test_ten_thousand_sheep_episode_frames(big_world):
    """A few frames while the flock moves: the same as the old drawing's."""
    scenario, _ = big_world
    for new, old in frames_both_ways(scenario, (320, 320), steps=2, every=1, seed=4):
        assert np.array_equal(new, old)
