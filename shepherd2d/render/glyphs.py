"""Small symbols drawn in both the paddock and the legend: crosses, plus signs, disc sprites."""

from __future__ import annotations

import pygame

from .colours import SPRITE_KEY, Colour
from .surfaces import rgb_surface


def draw_x(s: pygame.Surface, colour: Colour, x: int, y: int, r: int) -> None:
    """A 2 px wide x of half-size ``r`` centred on ``(x, y)`` (a dog's target)."""
    pygame.draw.line(s, colour, (x - r, y - r), (x + r, y + r), 2)
    pygame.draw.line(s, colour, (x - r, y + r), (x + r, y - r), 2)


def draw_plus(s: pygame.Surface, colour: Colour, x: int, y: int, r: int) -> None:
    """A 2 px wide + of half-size ``r`` centred on ``(x, y)`` (a flock's centre of mass)."""
    pygame.draw.line(s, colour, (x - r, y), (x + r, y), 2)
    pygame.draw.line(s, colour, (x, y - r), (x, y + r), 2)


def disc_sprite(radius: int, fill: Colour, edge: Colour | None) -> pygame.Surface:
    """A ``2 radius + 1`` px square sprite of a disc with a 1 px ``edge`` (or none).

    Sheep are drawn from a sprite (:class:`~.sprites.SpriteSet`) because that is much
    faster than a ``draw.circle`` per sheep; the corners are transparent (colour key).
    """
    d = 2 * radius + 1
    sprite = rgb_surface((d, d))
    sprite.fill(SPRITE_KEY)
    pygame.draw.circle(sprite, edge if edge is not None else fill, (radius, radius), radius)
    if edge is not None and radius > 1:
        pygame.draw.circle(sprite, fill, (radius, radius), radius - 1)
    sprite.set_colorkey(SPRITE_KEY)
    return sprite
