"""Stage 2, behaviours: where each dog goes this step.

A dog's behaviour (drive, collect or rest, chosen by the policy) gives it a target:
the driving point behind the GCM away from the goal, or the collecting point behind
the straggler away from the GCM (Strombom 2014); with obstacles in the way, away from the
flock's route waypoint (:mod:`.route`) instead of the goal.  Around obstacles the dog walks the
shortest visibility-graph path to that target; it holds still while a sheep is within
``stop_factor * r_a`` of it.  The planner's geometry is built here once per set of
obstacles (:func:`planner_geometry`) and only read by the per-step kernel.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .compiled import jit
from .geometry import ObstacleGeometry, empty_geometry, keep_out, push_out, segment_clear, unit
from .kernel_params import (
    CLEARANCE_MARGIN,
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
from .obstacles import CircleObstacle, Obstacle
from .random_streams import unit_random
from .route import RouteField, route_waypoint
from .scenario import Scenario

CIRCLE_NODES = 12
"""Way-points placed around each circular obstacle for the dog's planner."""


def planner_geometry(obstacles: Sequence[Obstacle], scenario: Scenario) -> ObstacleGeometry:
    """Convex pieces, outlines and visibility-graph way-points for the dog's planner."""
    if not obstacles:
        return empty_geometry()
    clearance = scenario.model.dog_radius
    offset = clearance + CLEARANCE_MARGIN
    verts, piece_start = [], [0]
    outline, outline_start = [], [0]
    circles, nodes = [], []
    for obstacle in obstacles:
        if isinstance(obstacle, CircleObstacle):
            circles.append((*obstacle.center, obstacle.radius))
            ring = (obstacle.radius + offset) / math.cos(math.pi / CIRCLE_NODES) + 0.01
            for q in range(CIRCLE_NODES):
                a = 2.0 * math.pi * (q + 0.5) / CIRCLE_NODES
                nodes.append(
                    (
                        obstacle.center[0] + ring * math.cos(a),
                        obstacle.center[1] + ring * math.sin(a),
                    )
                )
            continue
        for piece in obstacle.convex_pieces():
            verts.extend(piece)
            piece_start.append(len(verts))
        pts = np.asarray(obstacle.points)
        outline.extend(obstacle.points)
        outline_start.append(len(outline))
        count = len(pts)
        for v in range(count):
            prev, cur, nxt = pts[v - 1], pts[v], pts[(v + 1) % count]
            e1, e2 = cur - prev, nxt - cur
            if e1[0] * e2[1] - e1[1] * e2[0] <= 0:  # reflex corner: no use as a way-point
                continue
            n1 = np.array([e1[1], -e1[0]]) / np.linalg.norm(e1)
            n2 = np.array([e2[1], -e2[0]]) / np.linalg.norm(e2)
            bis = n1 + n2
            bis /= np.linalg.norm(bis)
            cos_half = max(float(np.dot(bis, n1)), 0.2)
            nodes.append(tuple(cur + bis * (offset / cos_half + 0.01)))
    size = scenario.paddock_size
    r = clearance
    keep = []
    for node in nodes:
        p = np.asarray(node)
        if not (r <= p[0] <= size - r and r <= p[1] <= size - r):
            continue
        if any(o.contains(p, clearance) for o in obstacles):
            continue
        keep.append(node)
    verts_arr = np.asarray(verts, dtype=float).reshape(-1, 2)
    piece_arr = np.asarray(piece_start, dtype=np.int64)
    circles_arr = np.asarray(circles, dtype=float).reshape(-1, 3)
    nodes_arr = np.asarray(keep, dtype=float).reshape(-1, 2)
    return ObstacleGeometry(
        verts=verts_arr,
        piece_start=piece_arr,
        circles=circles_arr,
        outline_verts=np.asarray(outline, dtype=float).reshape(-1, 2),
        outline_start=np.asarray(outline_start, dtype=np.int64),
        nodes=nodes_arr,
        vis=visibility(nodes_arr, verts_arr, piece_arr, circles_arr, clearance),
    )


@jit()
def visibility(
    nodes: np.ndarray,
    verts: np.ndarray,
    piece_start: np.ndarray,
    circles: np.ndarray,
    clearance: float,
) -> np.ndarray:
    """Which pairs of way-points see each other with the dog's clearance."""
    q = nodes.shape[0]
    vis = np.zeros((q, q), dtype=np.bool_)
    for a in range(q):
        for b in range(a + 1, q):
            ok = segment_clear(
                nodes[a, 0],
                nodes[a, 1],
                nodes[b, 0],
                nodes[b, 1],
                verts,
                piece_start,
                circles,
                clearance,
            )
            vis[a, b] = ok
            vis[b, a] = ok
    return vis


@jit()
def next_waypoint(
    sx: float, sy: float, tx: float, ty: float, geo: ObstacleGeometry, clearance: float
) -> tuple[float, float]:
    """First way-point of the shortest visibility-graph path from s to t."""
    verts, piece_start, circles, nodes, vis = (
        geo.verts,
        geo.piece_start,
        geo.circles,
        geo.nodes,
        geo.vis,
    )
    if segment_clear(sx, sy, tx, ty, verts, piece_start, circles, 0.0):
        return tx, ty
    q = nodes.shape[0]
    if q == 0:
        return tx, ty
    dist = np.full(q, np.inf)
    first = np.full(q, -1, dtype=np.int64)
    done = np.zeros(q, dtype=np.bool_)
    for v in range(q):
        if segment_clear(sx, sy, nodes[v, 0], nodes[v, 1], verts, piece_start, circles, 0.0):
            dist[v] = math.hypot(nodes[v, 0] - sx, nodes[v, 1] - sy)
            first[v] = v
    best_total, best_first = np.inf, -1
    for _ in range(q):
        u, du = -1, np.inf
        for v in range(q):
            if not done[v] and dist[v] < du:
                u, du = v, dist[v]
        if u < 0:
            break
        done[u] = True
        if du >= best_total:
            break
        if segment_clear(nodes[u, 0], nodes[u, 1], tx, ty, verts, piece_start, circles, clearance):
            total = du + math.hypot(tx - nodes[u, 0], ty - nodes[u, 1])
            if total < best_total:
                best_total, best_first = total, first[u]
        for v in range(q):
            if vis[u, v] and not done[v]:
                alt = du + math.hypot(nodes[v, 0] - nodes[u, 0], nodes[v, 1] - nodes[u, 1])
                if alt < dist[v]:
                    dist[v] = alt
                    first[v] = first[u]
    if best_first < 0:
        return tx, ty
    return nodes[best_first, 0], nodes[best_first, 1]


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
    exactly Strombom's."""
    e_noise, delta_s = prm[P_E], prm[P_DELTA_S]
    stop_r, collect_off, drive_off = prm[P_STOP_R], prm[P_COLLECT_OFF], prm[P_DRIVE_OFF]
    gx, gy, size, dog_r = prm[P_GOAL_X], prm[P_GOAL_Y], prm[P_SIZE], prm[P_DOG_R]
    clearance = dog_r
    margin = prm[P_CLEAR_MARGIN]
    outline_verts, outline_start, circles = geo.outline_verts, geo.outline_start, geo.circles
    has_obstacles = circles.shape[0] > 0 or geo.piece_start.shape[0] > 1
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
            if beh == DRIVE:
                ax, ay = gx, gy
                if use_route:
                    ax, ay = route_waypoint(route, geo, cx, cy, gx, gy)
                ux, uy = unit(cx - ax, cy - ay)
                tx, ty = cx + drive_off * ux, cy + drive_off * uy
            else:
                s = collect_index[k, j]
                fx, fy = perceived[k, j, s, 0], perceived[k, j, s, 1]
                ux, uy = unit(fx - cx, fy - cy)
                if use_route and not segment_clear(
                    fx, fy, cx, cy, geo.verts, geo.piece_start, circles, route.collect_clearance
                ):
                    ax, ay = route_waypoint(route, geo, fx, fy, gx, gy)
                    ux, uy = unit(fx - ax, fy - ay)
                tx, ty = fx + collect_off * ux, fy + collect_off * uy
            lo, hi = dog_r, size - dog_r
            tx, ty = min(hi, max(lo, tx)), min(hi, max(lo, ty))
            if has_obstacles:
                tx, ty = push_out(tx, ty, outline_verts, outline_start, circles, clearance + margin)
                tx, ty = min(hi, max(lo, tx)), min(hi, max(lo, ty))
            target[k, j, 0], target[k, j, 1] = tx, ty
            wx, wy = tx, ty
            if has_obstacles:
                wx, wy = next_waypoint(px, py, tx, ty, geo, clearance)
            waypoint[k, j, 0], waypoint[k, j, 1] = wx, wy
            # Strombom: the dog holds still while a (perceived) sheep is within stop_r.
            blocked = False
            for i in range(n_sheep):
                dx, dy = perceived[k, j, i, 0] - px, perceived[k, j, i, 1] - py
                if dx * dx + dy * dy < stop_r * stop_r:
                    blocked = True
                    break
            ex, ey = unit_random(rng, k)
            if blocked:
                continue
            dist = math.hypot(wx - px, wy - py)
            if dist == 0.0:
                continue
            hx, hy = unit((wx - px) / dist + e_noise * ex, (wy - py) / dist + e_noise * ey)
            step = min(delta_s, dist)
            qx, qy = keep_out(
                px + step * hx, py + step * hy, dog_r, size, outline_verts, outline_start, circles
            )
            disp[k, b, 0], disp[k, b, 1] = qx - px, qy - py
