"""The renderer's palette: every colour a frame uses, by what it shows."""

from __future__ import annotations

Colour = tuple[int, int, int]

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
DOG_EDGE: Colour = (0, 0, 0)
BEHAVIOUR_COLOURS: tuple[Colour, ...] = ((214, 39, 40), (31, 119, 180), (148, 103, 189))
"""drive, collect, rest (indexed by the behaviour code)."""
DOG_COLOURS: tuple[Colour, ...] = (
    (230, 159, 0),
    (0, 158, 115),
    (204, 121, 167),
    (86, 180, 233),
    (213, 94, 0),
    (0, 114, 178),
    (240, 228, 66),
)
"""Each dog's own colour when there are several (dog j takes entry j mod 7): its ring,
target, way-point line, trail and name in the heads-up text; the fill stays the
behaviour's colour.  One dog is drawn as before, without one."""
TRAIL: Colour = (120, 90, 60)
ROUTE: Colour = (60, 120, 200)
"""The flock's route to the goal (drawn faintly: mixed with the paddock's colour)."""
PREVIEW: Colour = (200, 120, 20)
"""Outline of the obstacle the live window would drop under the cursor."""
SPRITE_KEY: Colour = (255, 0, 255)
"""Transparent colour of the sprites (used by nothing that is drawn)."""


def mix(a: Colour, b: Colour, t: float) -> Colour:
    """``a`` blended towards ``b`` by ``t`` in [0, 1] (0 is ``a``), rounded per channel."""
    return (
        round(a[0] + (b[0] - a[0]) * t),
        round(a[1] + (b[1] - a[1]) * t),
        round(a[2] + (b[2] - a[2]) * t),
    )
