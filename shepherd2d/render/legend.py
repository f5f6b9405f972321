"""The legend under the paddock: one symbol and label per thing a frame shows."""

from __future__ import annotations

from collections.abc import Callable

import pygame

from .colours import (
    BEHAVIOUR_COLOURS,
    DOG_EDGE,
    F_N,
    GCM,
    PERCEIVED,
    SHEEP_EDGE,
    SHEEP_IN,
    SHEEP_OUT,
    Colour,
)
from .glyphs import draw_plus, draw_x

Symbol = Callable[[pygame.Surface, int, int], None]
"""Draws a legend symbol centred on ``(x, y)``."""
LegendItem = tuple[str, Symbol]


def legend_items(line: int, perceived: bool) -> list[LegendItem]:
    """The legend's (label, symbol) pairs for a font of line height ``line``.

    ``perceived`` adds the noisy sheep positions the dogs see (drawn only under
    perception noise, so only then explained).
    """
    r = max(2, round(line / 5))

    def disc(fill: Colour, edge: Colour | None = SHEEP_EDGE, radius: int = r) -> Symbol:
        def draw(s: pygame.Surface, x: int, y: int) -> None:
            pygame.draw.circle(s, edge or fill, (x, y), radius)
            if edge is not None:
                pygame.draw.circle(s, fill, (x, y), max(1, radius - 1))

        return draw

    def cross(s: pygame.Surface, x: int, y: int) -> None:
        draw_x(s, BEHAVIOUR_COLOURS[0], x, y, r + 1)

    def square(s: pygame.Surface, x: int, y: int) -> None:
        pygame.draw.rect(s, BEHAVIOUR_COLOURS[0], (x - r, y - r, 2 * r + 1, 2 * r + 1), 1)

    def gcm(s: pygame.Surface, x: int, y: int) -> None:
        pygame.draw.circle(s, F_N, (x, y), r + 2, 1)
        draw_plus(s, GCM, x, y, r + 1)

    dog_r = r + 1
    items = [
        ("sheep", disc(SHEEP_OUT)),
        ("in goal", disc(SHEEP_IN)),
        ("dog: drive", disc(BEHAVIOUR_COLOURS[0], DOG_EDGE, dog_r)),
        ("collect", disc(BEHAVIOUR_COLOURS[1], DOG_EDGE, dog_r)),
        ("rest", disc(BEHAVIOUR_COLOURS[2], DOG_EDGE, dog_r)),
        ("target", cross),
        ("way-point", square),
        ("GCM + f_N", gcm),
    ]
    if perceived:
        items.append(("perceived", disc(PERCEIVED, None, max(1, r // 2))))
    return items


def layout_legend(
    items: list[LegendItem], font: pygame.font.Font, line: int, pad: int, width: int
) -> list[list[tuple[int, int]]]:
    """Items per line as (item index, x); lines wrap to the frame ``width``.

    Each item takes a symbol cell ``line`` px wide, then its label, then a gap.
    """
    sym = line
    gap = max(4, line // 2)
    lines: list[list[tuple[int, int]]] = [[]]
    x = pad
    for i, (label, _) in enumerate(items):
        item_width = sym + font.size(label)[0]
        if lines[-1] and x + item_width > width - pad:
            lines.append([])
            x = pad
        lines[-1].append((i, x))
        x += item_width + gap
    return lines
