"""Stage 2, behaviours: where each dog goes this step.

A dog's behaviour (drive, collect or rest, chosen by the policy) gives it a target:
the driving point behind the GCM away from the goal, or the collecting point behind
the straggler away from the GCM (Strombom 2014); with obstacles in the way, away from the
flock's route waypoint (:mod:`.route`) instead of the goal.  Around obstacles the dog walks the
shortest visibility-graph path to that target (:mod:`.planner`); it holds still while a
sheep is within ``stop_factor * r_a`` of it.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import jit
from .geometry import (
    ObstacleGeometry,
    admitted,
    intrudes,
    intrudes_arrays,
    keep_out,
    push_out,
    segment_clear,
    unit,
)
from .kernel_params import (
    P_CLEAR_MARGIN,
    P_COLLECT_OFF,
    P_DELTA_S,
    P_DOG_R,
    P_DRIVE_OFF,
    P_E,
    P_GOAL_X,
    P_GOAL_Y,
    P_SIZE,
    P_STOP_R,
)
from .observation import DRIVE, REST
from .planner import next_waypoint
from .random_streams import unit_random
from .route import RouteField, route_waypoint

FLANK_ANGLES = 36
"""Candidate flank points tried each side of an inadmissible driving/collecting point
(every 180 / FLANK_ANGLES degrees round the flock, up to the opposite side)."""

FLANK_SIDE_BIAS = 0.05
"""Tie-break of the flank choice towards the side the dog already stands on (no flipping
between two equally good flanks, no walk through the flock)."""


@jit()
def admissible(
    tx: float,
    ty: float,
    lo: float,
    hi: float,
    has_obstacles: bool,
    geo: ObstacleGeometry,
    clearance: float,
) -> bool:
    """Whether a target lies in [lo, hi]^2 and ``clearance`` off every obstacle (where
    :func:`push_out` would leave it; called up to 2 FLANK_ANGLES times a step for a
    flank point, so it asks :func:`intrudes`, which moves nothing)."""
    if tx < lo or tx > hi or ty < lo or ty > hi:
        return False
    return not (has_obstacles and intrudes(tx, ty, geo, clearance))


@jit()
def flank_point(
    cx: float,
    cy: float,
    ux: float,
    uy: float,
    off: float,
    px: float,
    py: float,
    lo: float,
    hi: float,
    has_obstacles: bool,
    geo: ObstacleGeometry,
    clearance: float,
) -> tuple[bool, float, float]:
    """The admissible point c + off * rot(u) from which the dog's push best moves the
    flock (at c) along -u, the way the inadmissible point c + off * u would have.

    A push v = -rot(u) against a paddock wall the flock is close to (closer than the
    point's own reach) loses its component into that wall: the flock slides along it.
    Candidates every 180 / FLANK_ANGLES degrees both ways round c; the score is the
    remaining push along -u, plus ``FLANK_SIDE_BIAS`` times the alignment with the dog's
    own side of c.  None admissible: (False, ., .)."""
    near = off
    sx, sy = unit(px - cx, py - cy)
    circles, verts, start, box = geo.circles, geo.outline_verts, geo.outline_start, geo.outline_box
    clear, cell = geo.clear, geo.clear_cell
    best, bx, by, found = -1e300, cx, cy, False
    for q in range(1, 2 * FLANK_ANGLES + 1):
        sign = 1.0 if q % 2 == 1 else -1.0
        a = sign * math.pi * ((q + 1) // 2) / FLANK_ANGLES
        ca, sa = math.cos(a), math.sin(a)
        rx, ry = ca * ux - sa * uy, sa * ux + ca * uy
        tx, ty = cx + off * rx, cy + off * ry
        vx, vy = -rx, -ry
        if vx < 0.0 and cx - lo < near:
            vx = 0.0
        if vx > 0.0 and hi - cx < near:
            vx = 0.0
        if vy < 0.0 and cy - lo < near:
            vy = 0.0
        if vy > 0.0 and hi - cy < near:
            vy = 0.0
        score = -(vx * ux + vy * uy) + FLANK_SIDE_BIAS * (rx * sx + ry * sy)
        # Admissibility (the costly test) only matters for a candidate that would win.
        # (admissible(), spelt out: a call handing on the geometry costs more than the test)
        if (
            score > best
            and not (tx < lo or tx > hi or ty < lo or ty > hi)
            and not (
                has_obstacles
                and intrudes_arrays(tx, ty, circles, verts, start, box, clear, cell, clearance)
            )
        ):
            best, bx, by, found = score, tx, ty, True
    return found, bx, by


@jit()
def _no_closer(
    px: float, py: float, qx: float, qy: float, sheep: np.ndarray, n_sheep: int, stop_r: float
) -> bool:
    for i in range(n_sheep):
        dx, dy = sheep[i, 0] - px, sheep[i, 1] - py
        d2 = dx * dx + dy * dy
        if d2 < stop_r * stop_r:
            ex, ey = sheep[i, 0] - qx, sheep[i, 1] - qy
            if ex * ex + ey * ey < d2:
                return False
    return True


@jit()
def edge_round(
    px: float,
    py: float,
    hx: float,
    hy: float,
    step: float,
    sheep: np.ndarray,
    n_sheep: int,
    stop_r: float,
    near_i: int,
    wx: float,
    wy: float,
) -> tuple[float, float]:
    """The heading of a blocked dog bound for a flank point (see ``dog_displacements``)."""
    if _no_closer(px, py, px + step * hx, py + step * hy, sheep, n_sheep, stop_r):
        return hx, hy
    ax, ay = unit(px - sheep[near_i, 0], py - sheep[near_i, 1])
    tx, ty = -ay, ax
    if tx * (wx - px) + ty * (wy - py) < 0.0:
        tx, ty = ay, -ax
    if _no_closer(px, py, px + step * tx, py + step * ty, sheep, n_sheep, stop_r):
        return tx, ty
    return ax, ay


@jit()
def dog_displacements(
    pos: np.ndarray,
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
    """Each dog's desired displacement ``disp[k, N + j]`` for one step under its
    behaviour, with its target and next way-point (K, M, 2).

    With a route (obstacles, ``route`` on) the driving point lies behind the GCM on the
    line from the route's waypoint, and when the straggler cannot be pushed straight at
    the GCM the collecting point lies behind it on the line from its own waypoint; where
    those lines are clear the waypoint is the goal (the same floats), so the targets are
    exactly Strombom's.  ``drive_angle`` (K, M) turns a driving dog's point round the GCM
    by that angle (rad) off the line behind the flock; 0 is Strombom's point."""
    e_noise, delta_s = prm[P_E], prm[P_DELTA_S]
    stop_r, collect_off, drive_off = prm[P_STOP_R], prm[P_COLLECT_OFF], prm[P_DRIVE_OFF]
    gx, gy, size, dog_r = prm[P_GOAL_X], prm[P_GOAL_Y], prm[P_SIZE], prm[P_DOG_R]
    clearance = dog_r
    margin = prm[P_CLEAR_MARGIN]
    s_clear, s_cell = geo.clear, geo.clear_cell
    has_obstacles = geo.circles.shape[0] > 0 or geo.piece_start.shape[0] > 1
    use_route = has_obstacles and route.cells > 0
    for k in range(pos.shape[0]):
        if not active[k]:
            continue
        for j in range(n_dogs):
            b = n_sheep + j
            px, py = pos[k, b, 0], pos[k, b, 1]
            cx, cy = gcm[k, j, 0], gcm[k, j, 1]
            beh = behaviour[k, j]
            disp[k, b, 0] = 0.0
            disp[k, b, 1] = 0.0
            if beh == REST:
                target[k, j, 0], target[k, j, 1] = px, py
                waypoint[k, j, 0], waypoint[k, j, 1] = px, py
                continue
            straddle = False
            if beh == DRIVE and use_route:
                # A flock straddling an obstacle (its GCM inside it) cannot be driven: the
                # dog brings the sheep furthest from the GCM's nearer side round to it.
                qx, qy = push_out(cx, cy, geo, 0.0)
                straddle = qx != cx or qy != cy
            if straddle:
                qx, qy = push_out(cx, cy, geo, route.collect_clearance)
                s, best = 0, -1.0
                for i in range(n_sheep):
                    dx, dy = perceived[k, j, i, 0] - qx, perceived[k, j, i, 1] - qy
                    if dx * dx + dy * dy > best:
                        s, best = i, dx * dx + dy * dy
                fx, fy = perceived[k, j, s, 0], perceived[k, j, s, 1]
                ax, ay = next_waypoint(fx, fy, qx, qy, geo, clearance + margin)
                if ax == qx and ay == qy:
                    ax, ay = route_waypoint(route, geo, fx, fy, gx, gy)
                ux, uy = unit(fx - ax, fy - ay)
                bx, by, off = fx, fy, collect_off
            elif beh == DRIVE:
                ax, ay = gx, gy
                if use_route:
                    ax, ay = route_waypoint(route, geo, cx, cy, gx, gy)
                ux, uy = unit(cx - ax, cy - ay)
                turn = drive_angle[k, j]
                if turn != 0.0:
                    ca, sa = math.cos(turn), math.sin(turn)
                    ux, uy = ca * ux - sa * uy, sa * ux + ca * uy
                bx, by, off = cx, cy, drive_off
            else:
                s = collect_index[k, j]
                fx, fy = perceived[k, j, s, 0], perceived[k, j, s, 1]
                ux, uy = unit(fx - cx, fy - cy)
                if use_route and not segment_clear(fx, fy, cx, cy, geo, route.collect_clearance):
                    # Towards the flock round the obstacle: the first corner of the
                    # shortest path straggler -> GCM (the GCM moved out of the obstacle
                    # when the flock straddles it); no such path: along its own route.
                    qx, qy = push_out(cx, cy, geo, clearance + margin)
                    ax, ay = next_waypoint(fx, fy, qx, qy, geo, clearance + margin)
                    if ax == qx and ay == qy:
                        ax, ay = route_waypoint(route, geo, fx, fy, gx, gy)
                    ux, uy = unit(fx - ax, fy - ay)
                bx, by, off = fx, fy, collect_off
            tx, ty = bx + off * ux, by + off * uy
            lo, hi = dog_r, size - dog_r
            # Outside the paddock or in an obstacle: the flank point that still pushes the
            # flock (or straggler) the same way; none, or an admissible point: as before.
            flank = not admissible(
                tx,
                ty,
                lo,
                hi,
                has_obstacles,
                geo,
                clearance + margin,
            )
            if flank:
                flank, fx2, fy2 = flank_point(
                    bx,
                    by,
                    ux,
                    uy,
                    off,
                    px,
                    py,
                    lo + margin,
                    hi - margin,
                    has_obstacles,
                    geo,
                    clearance + 2.0 * margin,
                )
                if flank:
                    tx, ty = fx2, fy2
            tx, ty = min(hi, max(lo, tx)), min(hi, max(lo, ty))
            if has_obstacles:
                tx, ty = push_out(tx, ty, geo, clearance + margin)
                tx, ty = min(hi, max(lo, tx)), min(hi, max(lo, ty))
            target[k, j, 0], target[k, j, 1] = tx, ty
            wx, wy = tx, ty
            if has_obstacles:
                wx, wy = next_waypoint(px, py, tx, ty, geo, clearance)
            waypoint[k, j, 0], waypoint[k, j, 1] = wx, wy
            # Strombom: the dog holds still while a (perceived) sheep is within stop_r.
            blocked = False
            near_i, near_d2 = 0, np.inf
            for i in range(n_sheep):
                dx, dy = perceived[k, j, i, 0] - px, perceived[k, j, i, 1] - py
                d2 = dx * dx + dy * dy
                if d2 < near_d2:
                    near_i, near_d2 = i, d2
                if d2 < stop_r * stop_r:
                    blocked = True
                    if not flank:
                        break
            ex, ey = unit_random(rng, k)
            if blocked and not flank:
                continue
            dist = math.hypot(wx - px, wy - py)
            if dist == 0.0:
                continue
            hx, hy = unit((wx - px) / dist + e_noise * ex, (wy - py) / dist + e_noise * ey)
            step = min(delta_s, dist)
            if blocked:
                # On the way to a flank point the dog may still edge round the flock: a step
                # that takes it no closer to any sheep within stop_r, else along the nearest
                # sheep's tangent (the side of its target), else straight away from it.
                hx, hy = edge_round(
                    px, py, hx, hy, step, perceived[k, j], n_sheep, stop_r, near_i, wx, wy
                )
            qx, qy = px + step * hx, py + step * hy
            if not admitted(s_clear, s_cell, qx, qy, dog_r, size):
                qx, qy = keep_out(qx, qy, dog_r, size, geo)
            disp[k, b, 0], disp[k, b, 1] = qx - px, qy - py
