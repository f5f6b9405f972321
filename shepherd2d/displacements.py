"""Stages 2 and 3 in one compiled call: the dogs' behaviours, then the sheep's forces.

The obstacle geometry and the route arrive packed in one :class:`.terrain.Terrain`.  Each
episode still draws its random numbers dogs first, then sheep.
"""

from __future__ import annotations

import numpy as np

from .compiled import jit
from .dogs import dog_displacements
from .sheep import sheep_displacements
from .terrain import Terrain


@jit()
def displace(
    pos: np.ndarray,
    heading: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    rng: np.ndarray,
    active: np.ndarray,
    behaviour: np.ndarray,
    collect_index: np.ndarray,
    drive_angle: np.ndarray,
    perceived: np.ndarray,
    gcm: np.ndarray,
    terrain: Terrain,
    disp: np.ndarray,
    target: np.ndarray,
    waypoint: np.ndarray,
) -> None:
    """Every body's desired displacement for one step into ``disp`` (see the two stages)."""
    geo = terrain.geometry
    dog_displacements(
        pos,
        n_sheep,
        n_dogs,
        prm,
        rng,
        active,
        behaviour,
        collect_index,
        drive_angle,
        perceived,
        gcm,
        geo,
        terrain.route,
        disp,
        target,
        waypoint,
    )
    sheep_displacements(pos, heading, n_sheep, n_dogs, prm, rng, active, geo, disp)
