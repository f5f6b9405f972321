"""Headless episode rendering: frames as numpy arrays, videos as .mp4 or .gif.

Drawing happens on an off-screen ``pygame.Surface`` (no window, no audio); a frame
is an ``(H, W, 3)`` uint8 array.  The renderer only reads the world, so a rendered
episode has exactly the metrics of the same episode run without rendering.

- :mod:`.colours`: the palette.
- :mod:`.surfaces`: RGB surfaces whose memory is the frame array.
- :mod:`.glyphs`, :mod:`.legend`: symbols and the legend under the paddock.
- :mod:`.renderer`: :class:`Renderer`, one ``draw_*`` method per layer of a frame.
- :mod:`.video`: :class:`VideoWriter`, :func:`write_video` and the argument checks.
- :mod:`.episode`: :func:`episode_frames`, :func:`render_episode` (policy objects in).
- :mod:`.play`: :class:`~.play.PlayLoop`, the live window (``python -m shepherd2d play``);
  the one place that opens a real window, see :func:`~.play.open_window`.

``python -m shepherd2d render --policy strombom --noise 0.6 --seed 3 --out media/x.gif``
"""

from __future__ import annotations

# First, before anything imports pygame: SDL's environment (dummy video and audio
# drivers unless the user chose others; see ._sdl).
from ._sdl import USER_VIDEO_DRIVER

# isort: split
from .episode import episode_frames, render_episode
from .renderer import Renderer
from .video import (
    MAX_SIDE,
    VIDEO_FORMATS,
    VideoWriter,
    check_fps,
    check_output,
    check_size,
    write_video,
)

__all__ = [
    "MAX_SIDE",
    "USER_VIDEO_DRIVER",
    "VIDEO_FORMATS",
    "Renderer",
    "VideoWriter",
    "check_fps",
    "check_output",
    "check_size",
    "episode_frames",
    "render_episode",
    "write_video",
]
