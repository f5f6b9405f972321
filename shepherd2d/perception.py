"""Stage 1, perceive: what each dog sees of the flock.

Every dog perceives every sheep with Gaussian position noise (perception noise), and
from those perceived positions the global centre of mass (GCM), the sheep furthest
from it, and the paper's two state variables (distance GCM -> goal, distance
furthest sheep -> GCM).  With a route round obstacles the first is the route length
from the perceived GCM to the goal (:func:`.route.route_distance`): the straight distance,
the same float, wherever the segment GCM -> goal is clear.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import jit
from .kernel_params import P_GOAL_X, P_GOAL_Y, P_PERC_SD
from .random_streams import normal_pair
from .route import route_distance
from .terrain import Terrain


@jit()
def perceive(
    pos: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    rng: np.ndarray,
    active: np.ndarray,
    perceived: np.ndarray,
    gcm: np.ndarray,
    furthest: np.ndarray,
    d_gcm_goal: np.ndarray,
    d_far_gcm: np.ndarray,
    terrain: Terrain,
) -> None:
    """Fill ``perceived`` (K, M, N, 2), ``gcm`` (K, M, 2), ``furthest`` (K, M) and the
    two distances (K, M) for every active episode (without a route, ``route.cells == 0``,
    the straight distance)."""
    geo, route = terrain.geometry, terrain.route
    sd = prm[P_PERC_SD]
    gx, gy = prm[P_GOAL_X], prm[P_GOAL_Y]
    for k in range(pos.shape[0]):
        if not active[k]:
            continue
        for j in range(n_dogs):
            sx = 0.0
            sy = 0.0
            for i in range(n_sheep):
                px, py = pos[k, i, 0], pos[k, i, 1]
                if sd > 0.0:
                    nx, ny = normal_pair(rng, k)
                    px += sd * nx
                    py += sd * ny
                perceived[k, j, i, 0] = px
                perceived[k, j, i, 1] = py
                sx += px
                sy += py
            cx, cy = sx / n_sheep, sy / n_sheep
            gcm[k, j, 0], gcm[k, j, 1] = cx, cy
            best, best_i = -1.0, 0
            for i in range(n_sheep):
                dx, dy = perceived[k, j, i, 0] - cx, perceived[k, j, i, 1] - cy
                dist = dx * dx + dy * dy
                if dist > best:
                    best, best_i = dist, i
            furthest[k, j] = best_i
            d_far_gcm[k, j] = math.sqrt(best)
            if route.cells == 0:  # no route: route_distance's own answer, without the call
                d_gcm_goal[k, j] = math.hypot(cx - gx, cy - gy)
            else:
                d_gcm_goal[k, j] = route_distance(
                    cx, cy, gx, gy, geo, route.cells, route.cell, route.clearance, route.dist
                )
