"""SDL's environment, set before anything imports pygame (the render package imports this
module first): no window, no audio device, no pygame banner.

SDL reads the video driver only when the display is initialised, so the live window
(:func:`shepherd2d.render.play.open_window`) can still choose a real one when the dummy
driver is this package's default rather than the user's choice.
"""

from __future__ import annotations

import os

USER_VIDEO_DRIVER = os.environ.get("SDL_VIDEODRIVER")
"""``SDL_VIDEODRIVER`` as the user set it before the render package was imported
(None: unset, so the dummy driver below is ours)."""

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
