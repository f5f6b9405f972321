"""Many copies of a few small sprites drawn in one go: the sheep and the perceived sheep.

A frame of 10,000 sheep spends its time building the Python sequence of
(sprite, position) pairs that ``Surface.blits`` wants, not in the blitting itself.
From :data:`STAMP_MIN` sprites on, :meth:`SpriteSet.draw` instead writes the sprites'
pixels straight into the surface's memory with a compiled loop that does what the
blits do -- sprite after sprite in the given order (a later one covers an earlier
one), every pixel but the colour key copied as it is, clipped to the surface's clip
rectangle -- so the frame is the same, pixel for pixel (``tests/shepherd2d/render/test_sprites.py``
draws both ways).  Smaller sets, and surfaces whose memory is not plain RGB, are
blitted with one ``fblits`` call.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import repeat

import numpy as np
import pygame

from ..compiled import jit
from .surfaces import rgb_pixels

STAMP_MIN = 256
"""From this many sprites on, :meth:`SpriteSet.draw` writes pixels instead of blitting
(the paper's 20 sheep are blitted, as they always were)."""


class SpriteSet:
    """Colour-keyed, opaque sprites (:func:`~.glyphs.disc_sprite`), drawn many at a time.

    ``draw(s, corners, which)`` puts ``sprites[which[i]]`` with its top-left corner at
    ``corners[i]``, for ``i = 0, 1, ...`` in order.
    """

    def __init__(self, sprites: Sequence[pygame.Surface]) -> None:
        if not sprites:
            raise ValueError("SpriteSet: no sprites")
        self.sprites = tuple(sprites)
        self._objects = np.empty(len(self.sprites), dtype=object)
        for i, sprite in enumerate(self.sprites):
            self._objects[i] = sprite
        k = max(sp.get_width() * sp.get_height() for sp in self.sprites)
        self._offsets = np.zeros((len(self.sprites), k, 2), dtype=np.int64)
        self._colours = np.zeros((len(self.sprites), k, 3), dtype=np.uint8)
        self._counts = np.zeros(len(self.sprites), dtype=np.int64)
        for i, sprite in enumerate(self.sprites):
            if sprite.get_flags() & pygame.SRCALPHA or sprite.get_alpha() not in (None, 255):
                raise ValueError("SpriteSet: sprites must be opaque (a colour key only)")
            rgb = pygame.surfarray.array3d(sprite).transpose(1, 0, 2)  # (h, w, 3)
            key = sprite.get_colorkey()
            shown = np.ones(rgb.shape[:2], dtype=bool)
            if key is not None:
                shown = ~np.all(rgb == np.asarray(key[:3], dtype=np.uint8), axis=-1)
            rows, cols = np.nonzero(shown)  # row-major: the order does not matter
            n = len(rows)
            self._counts[i] = n
            self._offsets[i, :n, 0] = cols
            self._offsets[i, :n, 1] = rows
            self._colours[i, :n] = rgb[rows, cols]

    def draw(
        self,
        s: pygame.Surface,
        corners: np.ndarray,
        which: np.ndarray | None = None,
        *,
        stamp: bool | None = None,
    ) -> None:
        """Sprite ``which[i]`` (all sprite 0 without ``which``) at the (N, 2) integer
        pixel ``corners[i]``, one after the other, within ``s``'s clip rectangle.

        ``stamp`` forces the way (True: write pixels where the surface allows it; False:
        blit); by default sets of :data:`STAMP_MIN` or more are written.
        """
        corners = np.asarray(corners, dtype=np.int64).reshape(-1, 2)
        n = len(corners)
        if n == 0:
            return
        if which is None:
            which = np.zeros(n, dtype=np.intp)
        else:
            which = np.asarray(which, dtype=np.intp)
            if which.shape != (n,):
                raise ValueError("SpriteSet.draw: one sprite index per corner")
            if which.min() < 0 or which.max() >= len(self.sprites):
                raise ValueError("SpriteSet.draw: sprite index out of range")
        if stamp is None:
            stamp = n >= STAMP_MIN
        if stamp and self._stamp(s, corners, which):
            return
        # ``blits`` of the same pairs; the pairs are zipped from two lists, not built
        # one by one in Python (at 10,000 sprites that is what a frame costs)
        sources = (
            repeat(self.sprites[0]) if len(self.sprites) == 1 else self._objects[which].tolist()
        )
        s.fblits(list(zip(sources, corners.tolist(), strict=False)))

    def _stamp(self, s: pygame.Surface, corners: np.ndarray, which: np.ndarray) -> bool:
        """Write the sprites into ``s``'s pixels; False (nothing drawn) when ``s`` is not a
        plain RGB surface (:func:`~.surfaces.rgb_pixels`)."""
        pixels = rgb_pixels(s)
        if pixels is None:
            return False
        clip = s.get_clip().clip(s.get_rect())
        _stamp(
            pixels,
            clip.left,
            clip.top,
            clip.right,
            clip.bottom,
            corners,
            which,
            self._offsets,
            self._colours,
            self._counts,
        )
        del pixels  # unlocks the surface
        return True


@jit()
def _stamp(pixels, x0, y0, x1, y1, corners, which, offsets, colours, counts):  # type: ignore[no-untyped-def]
    """Sprite ``which[i]``'s shown pixels (``offsets``, ``colours``) at ``corners[i]``, in
    order, inside the columns ``x0 <= x < x1`` and rows ``y0 <= y < y1`` of ``pixels``
    (H, W, 3)."""
    for i in range(corners.shape[0]):
        cx = corners[i, 0]
        cy = corners[i, 1]
        w = which[i]
        for k in range(counts[w]):
            x = cx + offsets[w, k, 0]
            y = cy + offsets[w, k, 1]
            if x0 <= x < x1 and y0 <= y < y1:
                pixels[y, x, 0] = colours[w, k, 0]
                pixels[y, x, 1] = colours[w, k, 1]
                pixels[y, x, 2] = colours[w, k, 2]
