"""Off-screen pygame surfaces whose memory is already an ``(H, W, 3)`` RGB image."""

from __future__ import annotations

import sys

import numpy as np
import pygame

_RGB_MASKS = (
    (0xFF, 0xFF00, 0xFF0000, 0) if sys.byteorder == "little" else (0xFF0000, 0xFF00, 0xFF, 0)
)


def rgb_surface(size: tuple[int, int]) -> pygame.Surface:
    """A 24-bit surface whose pixel bytes are R, G, B in row-major order.

    Its memory is then already an (H, W, 3) image (rows are not padded when
    3 W is a multiple of 4, as for every width that is a multiple of 16), so a
    frame is one copy instead of pygame's (W, H) transpose.
    """
    return pygame.Surface(size, 0, 24, _RGB_MASKS)


def _is_rgb(surface: pygame.Surface) -> bool:
    """Whether ``surface``'s memory is an unpadded (H, W, 3) RGB image."""
    return (
        surface.get_bytesize() == 3
        and surface.get_pitch() == 3 * surface.get_width()
        and surface.get_masks() == _RGB_MASKS
    )


def rgb_pixels(surface: pygame.Surface) -> np.ndarray | None:
    """A writable (H, W, 3) uint8 view of ``surface``'s memory, or None when that memory
    is not such an image (see :func:`rgb_surface`).

    The surface is locked while the view lives (no blitting onto it meanwhile): drop
    the view as soon as the pixels are written.
    """
    if not _is_rgb(surface):
        return None
    w, h = surface.get_size()
    return np.frombuffer(surface.get_view("0"), dtype=np.uint8).reshape(h, w, 3)


def surface_array(surface: pygame.Surface) -> np.ndarray:
    """(H, W, 3) uint8 copy of a surface (pygame's own arrays are (W, H))."""
    w, h = surface.get_size()
    if _is_rgb(surface):
        view = surface.get_view("0")
        try:
            return np.frombuffer(view, dtype=np.uint8).reshape(h, w, 3).copy()
        finally:
            del view  # unlocks the surface
    data = pygame.image.tobytes(surface, "RGB")
    return np.frombuffer(bytearray(data), dtype=np.uint8).reshape(h, w, 3)
