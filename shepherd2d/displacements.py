"""Stages 2 and 3 in one compiled call: the dogs' behaviours, then the sheep's forces.

numba types a tuple argument in Python, at several microseconds a call -- as much as the
kernels themselves for a small batch -- while arrays and numbers are typed in C.  So the
one entry point takes the obstacle geometry and the route as their arrays and numbers
(:func:`displace` spreads them out) and rebuilds the named tuples inside compiled code,
where that costs nothing.  Each episode still draws its random numbers dogs first, then
sheep.
"""

from __future__ import annotations

import numpy as np

from .compiled import jit
from .dogs import dog_displacements
from .geometry import ObstacleGeometry
from .route import RouteField
from .sheep import sheep_displacements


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
    geo: ObstacleGeometry,
    route: RouteField,
    disp: np.ndarray,
    target: np.ndarray,
    waypoint: np.ndarray,
) -> None:
    """Every body's desired displacement for one step into ``disp`` (see the two stages)."""
    _displace(
        pos,
        heading,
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
        *geo,
        *route,
        disp,
        target,
        waypoint,
    )


@jit()
def _displace(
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
    verts: np.ndarray,
    piece_start: np.ndarray,
    circles: np.ndarray,
    outline_verts: np.ndarray,
    outline_start: np.ndarray,
    nodes: np.ndarray,
    vis: np.ndarray,
    piece_box: np.ndarray,
    outline_box: np.ndarray,
    clear: np.ndarray,
    clear_cell: float,
    cells: int,
    cell: float,
    clearance: float,
    collect_clearance: float,
    route_waypoint: np.ndarray,
    dist: np.ndarray,
    reach: np.ndarray,
    free: np.ndarray,
    disp: np.ndarray,
    target: np.ndarray,
    waypoint: np.ndarray,
) -> None:
    geo = ObstacleGeometry(
        verts,
        piece_start,
        circles,
        outline_verts,
        outline_start,
        nodes,
        vis,
        piece_box,
        outline_box,
        clear,
        clear_cell,
    )
    route = RouteField(cells, cell, clearance, collect_clearance, route_waypoint, dist, reach, free)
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
        route,
        disp,
        target,
        waypoint,
    )
    sheep_displacements(pos, heading, n_sheep, n_dogs, prm, rng, active, geo, disp)
