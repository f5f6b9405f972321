"""Stage 3, forces: the Strombom (2014) sheep rule, with the paper's actuation noise.

A sheep within r_s of a dog steps delta along
``H' = h H + c C + rho_a R_a + rho_s R_s + e eps`` (inertia, attraction to the centre
of its n nearest neighbours, repulsion from sheep closer than r_a, repulsion from the
dogs, angular noise); otherwise it grazes: with probability p_graze a random step,
plus r_a repulsion when ``graze_repulsion``.  Actuation noise (Eqs. 15-16) enters as
the chosen reading says (docs/MODEL.md).  No sheep is asked to step into a wall or
obstacle: the engine resolves the rest (other bodies).
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import jit
from .geometry import ObstacleGeometry, admitted, keep_out, unit
from .kernel_params import (
    NOISE_HEADING,
    NOISE_INFLUENCE,
    P_C,
    P_DELTA,
    P_E,
    P_GRAZE_REP,
    P_H,
    P_LAMBDA,
    P_N_NEIGH,
    P_NOISE_MODEL,
    P_P_GRAZE,
    P_R_A,
    P_R_S,
    P_RHO_A,
    P_RHO_S,
    P_SHEEP_R,
    P_SIZE,
)
from .neighbours import bin_points, grid_buffers, nearest, within
from .random_streams import normal_pair, uniform, unit_random

DIRECT_MAX = 64
"""Flocks up to this size ask every pair (cheaper than a grid); larger ones the grid of
:mod:`.neighbours`, which gives the same neighbours in the same order."""


@jit()
def sheep_displacements(
    pos: np.ndarray,
    heading: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    rng: np.ndarray,
    active: np.ndarray,
    geo: ObstacleGeometry,
    disp: np.ndarray,
) -> None:
    """Each sheep's desired displacement ``disp[k, i]`` for one step and its new unit
    heading; the records after the dogs (static bodies) get zero."""
    r_s, r_a = prm[P_R_S], prm[P_R_A]
    rho_a, c_att, rho_s = prm[P_RHO_A], prm[P_C], prm[P_RHO_S]
    h_inertia, e_noise = prm[P_H], prm[P_E]
    delta, p_graze, lam, size = prm[P_DELTA], prm[P_P_GRAZE], prm[P_LAMBDA], prm[P_SIZE]
    sheep_r, graze_rep = prm[P_SHEEP_R], prm[P_GRAZE_REP] > 0.5
    s_clear, s_cell = geo.clear, geo.clear_cell
    n_neigh = int(prm[P_N_NEIGH])
    noise_model = int(prm[P_NOISE_MODEL])
    n_b = n_sheep + n_dogs
    use_all = n_neigh <= 0 or n_neigh >= n_sheep - 1
    nn_dist = np.empty(n_sheep)
    nn_idx = np.empty(n_sheep, dtype=np.int64)
    near_idx = np.empty(n_sheep, dtype=np.int64)
    gridded = n_sheep > DIRECT_MAX
    cell_of, start, order = grid_buffers(n_sheep if gridded else 0)
    x0 = y0 = h = 0.0
    cols = rows = 0
    for k in range(pos.shape[0]):
        if not active[k]:
            continue
        if gridded:
            x0, y0, h, cols, rows = bin_points(pos[k], n_sheep, r_a, cell_of, start, order)
        total_x, total_y = 0.0, 0.0
        for i in range(n_sheep):
            total_x += pos[k, i, 0]
            total_y += pos[k, i, 1]
        for i in range(n_sheep):
            xi, yi = pos[k, i, 0], pos[k, i, 1]
            # repulsion from dogs within r_s
            sdx, sdy, influenced = 0.0, 0.0, False
            for j in range(n_dogs):
                dx, dy = xi - pos[k, n_sheep + j, 0], yi - pos[k, n_sheep + j, 1]
                d = math.hypot(dx, dy)
                if d < r_s:
                    influenced = True
                    if d > 0.0:
                        sdx += dx / d
                        sdy += dy / d
            sdx, sdy = unit(sdx, sdy)
            # repulsion from sheep within r_a, attraction to the nearest neighbours' centre
            rax, ray = 0.0, 0.0
            lx, ly, count = 0.0, 0.0, 0
            if gridded:  # the same neighbours in the same (index) order, from the grid
                for q in range(within(pos[k], i, r_a, cell_of, start, order, cols, rows, near_idx)):
                    o = near_idx[q]
                    dx, dy = xi - pos[k, o, 0], yi - pos[k, o, 1]
                    d = math.sqrt(dx * dx + dy * dy)
                    rax += dx / d
                    ray += dy / d
            else:
                for o in range(n_sheep):
                    if o == i:
                        continue
                    dx, dy = xi - pos[k, o, 0], yi - pos[k, o, 1]
                    d2 = dx * dx + dy * dy
                    if d2 < r_a * r_a and d2 > 0.0:
                        d = math.sqrt(d2)
                        rax += dx / d
                        ray += dy / d
                    if not use_all:
                        nn_dist[count] = d2
                        nn_idx[count] = o
                        count += 1
            rax, ray = unit(rax, ray)
            ex, ey = unit_random(rng, k)
            if influenced:
                if use_all:
                    others = n_sheep - 1
                    lcx, lcy = (
                        ((total_x - xi) / others, (total_y - yi) / others)
                        if others > 0
                        else (xi, yi)
                    )
                else:
                    if gridded:
                        nearest(
                            pos[k],
                            i,
                            n_neigh,
                            x0,
                            y0,
                            h,
                            cell_of,
                            start,
                            order,
                            cols,
                            rows,
                            nn_dist,
                            nn_idx,
                            near_idx,
                        )
                    else:
                        by_distance = np.argsort(nn_dist[:count])
                        for q in range(n_neigh):
                            near_idx[q] = nn_idx[by_distance[q]]
                    lx, ly = 0.0, 0.0
                    for q in range(n_neigh):
                        lx += pos[k, near_idx[q], 0]
                        ly += pos[k, near_idx[q], 1]
                    lcx, lcy = lx / n_neigh, ly / n_neigh
                cux, cuy = unit(lcx - xi, lcy - yi)
                if lam > 0.0 and noise_model == NOISE_INFLUENCE:
                    nx, ny = normal_pair(rng, k)
                    sdx, sdy = unit(sdx + lam * nx, sdy + lam * ny)
                hx = (
                    h_inertia * heading[k, i, 0]
                    + c_att * cux
                    + rho_a * rax
                    + rho_s * sdx
                    + e_noise * ex
                )
                hy = (
                    h_inertia * heading[k, i, 1]
                    + c_att * cuy
                    + rho_a * ray
                    + rho_s * sdy
                    + e_noise * ey
                )
                hx, hy = unit(hx, hy)
                mx, my = delta * hx, delta * hy
                if lam > 0.0 and noise_model != NOISE_INFLUENCE:
                    nx, ny = normal_pair(rng, k)
                    if noise_model == NOISE_HEADING:
                        hx, hy = unit(hx + lam * nx, hy + lam * ny)
                        mx, my = delta * hx, delta * hy
                    else:  # literal, calibrated, displacement: noise added to the step
                        mx, my = delta * (hx + lam * nx), delta * (hy + lam * ny)
            else:
                vx, vy = 0.0, 0.0
                if graze_rep:
                    vx, vy = rho_a * rax, rho_a * ray
                if uniform(rng, k) < p_graze:
                    vx += ex
                    vy += ey
                vx, vy = unit(vx, vy)
                mx, my = delta * vx, delta * vy
            ux, uy = unit(mx, my)
            qx, qy = xi + mx, yi + my
            if not admitted(s_clear, s_cell, qx, qy, sheep_r, size):
                qx, qy = keep_out(qx, qy, sheep_r, size, geo)
            disp[k, i, 0], disp[k, i, 1] = qx - xi, qy - yi
            if ux != 0.0 or uy != 0.0:
                heading[k, i, 0], heading[k, i, 1] = ux, uy
        for b in range(n_b, disp.shape[1]):
            disp[k, b, 0] = 0.0
            disp[k, b, 1] = 0.0
