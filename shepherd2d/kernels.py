"""Compiled per-step kernels for a batch of K independent episodes.

One call advances every episode of the batch, so the Python overhead per step
is paid once for the whole batch.  Each episode draws from its own SplitMix64
stream (``rng[k]``) in a fixed order, so an episode's trajectory does not depend
on which other episodes share its batch.

Array conventions: ``pos[k, :N]`` sheep, ``pos[k, N:N+M]`` dogs; behaviours are
``DRIVE = 0``, ``COLLECT = 1``, ``REST = 2``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .observation import COLLECT, DRIVE, REST

# Layout of the float parameter vector handed to the kernels (keeps call overhead low).
P_R_S, P_R_A, P_RHO_A, P_C, P_RHO_S, P_H, P_E, P_DELTA, P_DELTA_S, P_P_GRAZE = range(10)
P_STOP_R, P_COLLECT_OFF, P_DRIVE_OFF, P_LAMBDA, P_GOAL_X, P_GOAL_Y, P_SIZE = range(10, 17)
P_DOG_R, P_PERC_SD, P_GRAZE_REP, P_N_NEIGH, P_NOISE_MODEL, P_CLEAR_MARGIN = range(17, 23)
P_SHEEP_R = 23
N_PARAMS = 24
NOISE_CODES = {"influence": 0, "literal": 1, "heading": 2, "displacement": 3}

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0


@njit(cache=True, inline="always")
def _uniform(rng: np.ndarray, k: int) -> float:
    """SplitMix64 step of stream k, as a double in [0, 1)."""
    rng[k] += _GOLDEN
    z = rng[k]
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * _INV53


@njit(cache=True, inline="always")
def _normal_pair(rng: np.ndarray, k: int) -> tuple[float, float]:
    """Two independent standard normals (Box-Muller)."""
    u1 = 1.0 - _uniform(rng, k)
    u2 = _uniform(rng, k)
    radius = math.sqrt(-2.0 * math.log(u1))
    return radius * math.cos(2.0 * math.pi * u2), radius * math.sin(2.0 * math.pi * u2)


@njit(cache=True, inline="always")
def _unit_random(rng: np.ndarray, k: int) -> tuple[float, float]:
    angle = 2.0 * math.pi * _uniform(rng, k)
    return math.cos(angle), math.sin(angle)


@njit(cache=True, inline="always")
def _unit(x: float, y: float) -> tuple[float, float]:
    norm = math.sqrt(x * x + y * y)
    if norm == 0.0:
        return 0.0, 0.0
    return x / norm, y / norm


@njit(cache=True)
def observe(
    pos: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    rng: np.ndarray,
    active: np.ndarray,
    perceived: np.ndarray,
    gcm: np.ndarray,
    far_idx: np.ndarray,
    d_goal: np.ndarray,
    d_far: np.ndarray,
) -> None:
    """What each dog perceives: noisy sheep positions, their GCM, the furthest sheep."""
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
                    nx, ny = _normal_pair(rng, k)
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
            far_idx[k, j] = best_i
            d_far[k, j] = math.sqrt(best)
            d_goal[k, j] = math.hypot(cx - gx, cy - gy)


# ---------------------------------------------------------------- geometry for the dog


@njit(cache=True, inline="always")
def _point_segment_distance(
    px: float, py: float, ax: float, ay: float, bx: float, by: float
) -> float:
    abx, aby = bx - ax, by - ay
    denom = abx * abx + aby * aby
    t = 0.0 if denom == 0.0 else ((px - ax) * abx + (py - ay) * aby) / denom
    t = min(1.0, max(0.0, t))
    return math.hypot(ax + t * abx - px, ay + t * aby - py)


@njit(cache=True, inline="always")
def _orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True)
def _segment_distance(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float, dy: float
) -> float:
    o1 = _orient(ax, ay, bx, by, cx, cy)
    o2 = _orient(ax, ay, bx, by, dx, dy)
    o3 = _orient(cx, cy, dx, dy, ax, ay)
    o4 = _orient(cx, cy, dx, dy, bx, by)
    if o1 * o2 < 0.0 and o3 * o4 < 0.0:
        return 0.0
    return min(
        min(
            _point_segment_distance(ax, ay, cx, cy, dx, dy),
            _point_segment_distance(bx, by, cx, cy, dx, dy),
        ),
        min(
            _point_segment_distance(cx, cy, ax, ay, bx, by),
            _point_segment_distance(dx, dy, ax, ay, bx, by),
        ),
    )


@njit(cache=True)
def _inside_convex(px: float, py: float, verts: np.ndarray, start: int, stop: int) -> bool:
    for v in range(start, stop):
        w = v + 1 if v + 1 < stop else start
        if _orient(verts[v, 0], verts[v, 1], verts[w, 0], verts[w, 1], px, py) < 0.0:
            return False
    return True


@njit(cache=True)
def segment_clear(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    verts: np.ndarray,
    piece_start: np.ndarray,
    circles: np.ndarray,
    clearance: float,
) -> bool:
    """True when the segment a-b keeps at least ``clearance`` from every obstacle."""
    for c in range(circles.shape[0]):
        d = _point_segment_distance(circles[c, 0], circles[c, 1], ax, ay, bx, by)
        if d < circles[c, 2] + clearance:
            return False
    for p in range(piece_start.shape[0] - 1):
        start, stop = piece_start[p], piece_start[p + 1]
        if _inside_convex(ax, ay, verts, start, stop) or _inside_convex(bx, by, verts, start, stop):
            return False
        for v in range(start, stop):
            w = v + 1 if v + 1 < stop else start
            d = _segment_distance(
                ax, ay, bx, by, verts[v, 0], verts[v, 1], verts[w, 0], verts[w, 1]
            )
            if d < clearance or (clearance == 0.0 and d == 0.0):
                return False
    return True


@njit(cache=True)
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


@njit(cache=True)
def _push_out(
    tx: float,
    ty: float,
    verts_outline: np.ndarray,
    outline_start: np.ndarray,
    circles: np.ndarray,
    clearance: float,
) -> tuple[float, float]:
    """Move a target point out of (and ``clearance`` away from) every obstacle."""
    for _ in range(4):
        moved = False
        for c in range(circles.shape[0]):
            dx, dy = tx - circles[c, 0], ty - circles[c, 1]
            dist = math.hypot(dx, dy)
            need = circles[c, 2] + clearance
            if dist < need:
                ux, uy = (dx / dist, dy / dist) if dist > 0.0 else (1.0, 0.0)
                tx, ty = circles[c, 0] + ux * need, circles[c, 1] + uy * need
                moved = True
        for p in range(outline_start.shape[0] - 1):
            start, stop = outline_start[p], outline_start[p + 1]
            inside = False
            best, bx, by = 1e300, 0.0, 0.0
            for v in range(start, stop):
                w = v + 1 if v + 1 < stop else start
                x1, y1 = verts_outline[v, 0], verts_outline[v, 1]
                x2, y2 = verts_outline[w, 0], verts_outline[w, 1]
                if (y1 > ty) != (y2 > ty) and x1 + (ty - y1) * (x2 - x1) / (y2 - y1) > tx:
                    inside = not inside
                ex, ey = x2 - x1, y2 - y1
                den = ex * ex + ey * ey
                t = (
                    0.0
                    if den == 0.0
                    else min(1.0, max(0.0, ((tx - x1) * ex + (ty - y1) * ey) / den))
                )
                nx, ny = x1 + t * ex, y1 + t * ey
                d = math.hypot(nx - tx, ny - ty)
                if d < best:
                    best, bx, by = d, nx, ny
            if inside or best < clearance:
                if best > 0.0:
                    ux, uy = (bx - tx) / best, (by - ty) / best
                    if not inside:
                        ux, uy = -ux, -uy
                else:
                    ux, uy = 1.0, 0.0
                tx, ty = bx + ux * clearance, by + uy * clearance
                moved = True
        if not moved:
            break
    return tx, ty


@njit(cache=True)
def _next_waypoint(
    sx: float,
    sy: float,
    tx: float,
    ty: float,
    verts: np.ndarray,
    piece_start: np.ndarray,
    circles: np.ndarray,
    nodes: np.ndarray,
    vis: np.ndarray,
    clearance: float,
) -> tuple[float, float]:
    """First way-point of the shortest visibility-graph path from s to t."""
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


@njit(cache=True)
def _keep_out(
    qx: float,
    qy: float,
    radius: float,
    size: float,
    outline_verts: np.ndarray,
    outline_start: np.ndarray,
    circles: np.ndarray,
) -> tuple[float, float]:
    """Nearest admissible position for a body of ``radius``: inside the walls and
    outside every obstacle (judged on the obstacles' outlines, not their convex
    pieces, whose shared inner edges are no surface)."""
    for _ in range(3):
        px, py = qx, qy
        if circles.shape[0] > 0 or outline_start.shape[0] > 1:
            qx, qy = _push_out(qx, qy, outline_verts, outline_start, circles, radius)
        lo, hi = radius, size - radius
        qx, qy = min(hi, max(lo, qx)), min(hi, max(lo, qy))
        if qx == px and qy == py:
            break
    return qx, qy


@njit(cache=True)
def enforce_bounds(
    pos: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    active: np.ndarray,
    outline_verts: np.ndarray,
    outline_start: np.ndarray,
    circles: np.ndarray,
    moved: np.ndarray,
) -> int:
    """Put back any body the engine's soft contacts let sink into a wall or obstacle.

    Chipmunk resolves overlaps gradually (and a crowd can shove a body into a wall),
    so after each step bodies are projected onto the admissible region; ``moved[k, b]``
    marks the ones whose positions must be written back.  Returns how many moved.
    """
    size, sheep_r, dog_r = prm[P_SIZE], prm[P_SHEEP_R], prm[P_DOG_R]
    open_field = circles.shape[0] == 0 and outline_start.shape[0] <= 1
    count = 0
    for k in range(pos.shape[0]):
        if not active[k]:
            continue
        for b in range(n_sheep + n_dogs):
            radius = sheep_r if b < n_sheep else dog_r
            x, y = pos[k, b, 0], pos[k, b, 1]
            if open_field and radius <= x <= size - radius and radius <= y <= size - radius:
                continue
            qx, qy = _keep_out(x, y, radius, size, outline_verts, outline_start, circles)
            if qx != x or qy != y:
                pos[k, b, 0], pos[k, b, 1] = qx, qy
                moved[k, b] = True
                count += 1
    return count


# ---------------------------------------------------------------- one step of behaviour


@njit(cache=True)
def act(
    pos: np.ndarray,
    heading: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    rng: np.ndarray,
    active: np.ndarray,
    behaviour: np.ndarray,
    collect_idx: np.ndarray,
    perceived: np.ndarray,
    gcm: np.ndarray,
    verts: np.ndarray,
    piece_start: np.ndarray,
    circles: np.ndarray,
    outline_verts: np.ndarray,
    outline_start: np.ndarray,
    nodes: np.ndarray,
    vis: np.ndarray,
    disp: np.ndarray,
    target: np.ndarray,
    waypoint: np.ndarray,
) -> None:
    """Desired displacement of every body for one step: dogs by behaviour, sheep by Strombom.

    Writes ``disp[k, b]`` (m per step), the dogs' targets and next way-points, and the
    sheep's new unit headings.
    """
    r_s, r_a = prm[P_R_S], prm[P_R_A]
    rho_a, c_att, rho_s, h_inertia, e_noise = (
        prm[P_RHO_A],
        prm[P_C],
        prm[P_RHO_S],
        prm[P_H],
        prm[P_E],
    )
    delta, delta_s, p_graze = prm[P_DELTA], prm[P_DELTA_S], prm[P_P_GRAZE]
    stop_r, collect_off, drive_off = prm[P_STOP_R], prm[P_COLLECT_OFF], prm[P_DRIVE_OFF]
    lam, gx, gy, size = prm[P_LAMBDA], prm[P_GOAL_X], prm[P_GOAL_Y], prm[P_SIZE]
    dog_r, sheep_r, graze_rep = prm[P_DOG_R], prm[P_SHEEP_R], prm[P_GRAZE_REP] > 0.5
    n_neigh = int(prm[P_N_NEIGH])
    noise_model = int(prm[P_NOISE_MODEL])
    clearance = dog_r
    margin = prm[P_CLEAR_MARGIN]
    has_obstacles = circles.shape[0] > 0 or piece_start.shape[0] > 1
    n_b = n_sheep + n_dogs
    use_all = n_neigh <= 0 or n_neigh >= n_sheep - 1
    nn_dist = np.empty(n_sheep)
    nn_idx = np.empty(n_sheep, dtype=np.int64)
    for k in range(pos.shape[0]):
        if not active[k]:
            continue
        # ---- dogs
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
                ux, uy = _unit(cx - gx, cy - gy)
                tx, ty = cx + drive_off * ux, cy + drive_off * uy
            else:
                s = collect_idx[k, j]
                fx, fy = perceived[k, j, s, 0], perceived[k, j, s, 1]
                ux, uy = _unit(fx - cx, fy - cy)
                tx, ty = fx + collect_off * ux, fy + collect_off * uy
            lo, hi = dog_r, size - dog_r
            tx, ty = min(hi, max(lo, tx)), min(hi, max(lo, ty))
            if has_obstacles:
                tx, ty = _push_out(
                    tx, ty, outline_verts, outline_start, circles, clearance + margin
                )
                tx, ty = min(hi, max(lo, tx)), min(hi, max(lo, ty))
            target[k, j, 0], target[k, j, 1] = tx, ty
            wx, wy = tx, ty
            if has_obstacles:
                wx, wy = _next_waypoint(
                    px, py, tx, ty, verts, piece_start, circles, nodes, vis, clearance
                )
            waypoint[k, j, 0], waypoint[k, j, 1] = wx, wy
            # Strombom: the dog holds still while a (perceived) sheep is within stop_r.
            blocked = False
            for i in range(n_sheep):
                dx, dy = perceived[k, j, i, 0] - px, perceived[k, j, i, 1] - py
                if dx * dx + dy * dy < stop_r * stop_r:
                    blocked = True
                    break
            ex, ey = _unit_random(rng, k)
            if blocked:
                continue
            dist = math.hypot(wx - px, wy - py)
            if dist == 0.0:
                continue
            hx, hy = _unit((wx - px) / dist + e_noise * ex, (wy - py) / dist + e_noise * ey)
            step = min(delta_s, dist)
            qx, qy = _keep_out(
                px + step * hx, py + step * hy, dog_r, size, outline_verts, outline_start, circles
            )
            disp[k, b, 0], disp[k, b, 1] = qx - px, qy - py
        # ---- sheep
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
            sdx, sdy = _unit(sdx, sdy)
            # repulsion from sheep within r_a, attraction to the nearest neighbours' centre
            rax, ray = 0.0, 0.0
            lx, ly, count = 0.0, 0.0, 0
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
            rax, ray = _unit(rax, ray)
            ex, ey = _unit_random(rng, k)
            if influenced:
                if use_all:
                    others = n_sheep - 1
                    lcx, lcy = (
                        ((total_x - xi) / others, (total_y - yi) / others)
                        if others > 0
                        else (xi, yi)
                    )
                else:
                    order = np.argsort(nn_dist[:count])
                    lx, ly = 0.0, 0.0
                    for q in range(n_neigh):
                        lx += pos[k, nn_idx[order[q]], 0]
                        ly += pos[k, nn_idx[order[q]], 1]
                    lcx, lcy = lx / n_neigh, ly / n_neigh
                cux, cuy = _unit(lcx - xi, lcy - yi)
                if lam > 0.0 and noise_model == 0:
                    nx, ny = _normal_pair(rng, k)
                    sdx, sdy = _unit(sdx + lam * nx, sdy + lam * ny)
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
                hx, hy = _unit(hx, hy)
                mx, my = delta * hx, delta * hy
                if lam > 0.0 and noise_model != 0:
                    nx, ny = _normal_pair(rng, k)
                    if noise_model == 2:
                        hx, hy = _unit(hx + lam * nx, hy + lam * ny)
                        mx, my = delta * hx, delta * hy
                    else:
                        mx, my = delta * (hx + lam * nx), delta * (hy + lam * ny)
            else:
                vx, vy = 0.0, 0.0
                if graze_rep:
                    vx, vy = rho_a * rax, rho_a * ray
                if _uniform(rng, k) < p_graze:
                    vx += ex
                    vy += ey
                vx, vy = _unit(vx, vy)
                mx, my = delta * vx, delta * vy
            ux, uy = _unit(mx, my)
            qx, qy = _keep_out(
                xi + mx, yi + my, sheep_r, size, outline_verts, outline_start, circles
            )
            disp[k, i, 0], disp[k, i, 1] = qx - xi, qy - yi
            if ux != 0.0 or uy != 0.0:
                heading[k, i, 0], heading[k, i, 1] = ux, uy
        for b in range(n_b, disp.shape[1]):
            disp[k, b, 0] = 0.0
            disp[k, b, 1] = 0.0


CONTACT_MARGIN = 0.05
"""Bodies closer than their radii plus this (m) count as touching for the contact trial."""


@njit(cache=True, inline="always")
def _touches(
    xs: np.ndarray, ys: np.ndarray, a: int, b: int, n_sheep: int, sheep_r: float, dog_r: float
) -> bool:
    reach = (sheep_r if a < n_sheep else dog_r) + (sheep_r if b < n_sheep else dog_r)
    reach += CONTACT_MARGIN
    dx, dy = xs[b] - xs[a], ys[b] - ys[a]
    return dx * dx + dy * dy < reach * reach


@njit(cache=True)
def plan_physics(
    pos: np.ndarray,
    disp: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    active: np.ndarray,
    max_travel: float,
    substeps: np.ndarray,
    trial: np.ndarray,
) -> None:
    """Per episode: how many sub-steps keep every body's travel below ``max_travel``,
    and whether two bodies would touch after the first sub-step (only then is the
    contact trial step needed; static geometry is already kept out by the kernel)."""
    sheep_r, dog_r = prm[P_SHEEP_R], prm[P_DOG_R]
    n_b = n_sheep + n_dogs
    xs = np.empty(n_b)
    ys = np.empty(n_b)
    for k in range(disp.shape[0]):
        if not active[k]:
            substeps[k] = 0
            trial[k] = False
            continue
        best = 0.0
        for b in range(n_b):
            d2 = disp[k, b, 0] * disp[k, b, 0] + disp[k, b, 1] * disp[k, b, 1]
            if d2 > best:
                best = d2
        n = max(1, math.ceil(math.sqrt(best) / max_travel - 1e-12))
        substeps[k] = n
        for b in range(n_b):
            xs[b] = pos[k, b, 0] + disp[k, b, 0] / n
            ys[b] = pos[k, b, 1] + disp[k, b, 1] / n
        touching = False
        if n_b <= 64:  # small flocks: every pair is cheaper than a sort
            for a in range(n_b):
                for b in range(a + 1, n_b):
                    if _touches(xs, ys, a, b, n_sheep, sheep_r, dog_r):
                        touching = True
                        break
                if touching:
                    break
            trial[k] = touching
            continue
        # Sort and sweep along x: only bodies closer in x than the largest reach can touch.
        order = np.argsort(xs)
        max_reach = 2.0 * max(sheep_r, dog_r) + CONTACT_MARGIN
        for ia in range(n_b):
            a = order[ia]
            for ib in range(ia + 1, n_b):
                b = order[ib]
                if xs[b] - xs[a] >= max_reach:
                    break
                if _touches(xs, ys, a, b, n_sheep, sheep_r, dog_r):
                    touching = True
                    break
            if touching:
                break
        trial[k] = touching


@njit(cache=True)
def account(
    pos: np.ndarray,
    prev_dogs: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    goal_radius: float,
    active: np.ndarray,
    behaviour: np.ndarray,
    last_behaviour: np.ndarray,
    counts: np.ndarray,
    switches: np.ndarray,
    path: np.ndarray,
    gcm_sum: np.ndarray,
    success: np.ndarray,
) -> None:
    """Per-step bookkeeping after physics: behaviour counts, switches, path, success."""
    gx, gy = prm[P_GOAL_X], prm[P_GOAL_Y]
    for k in range(pos.shape[0]):
        if not active[k]:
            continue
        for j in range(n_dogs):
            beh = behaviour[k, j]
            counts[k, beh] += 1
            if last_behaviour[k, j] >= 0 and last_behaviour[k, j] != beh:
                switches[k] += 1
            last_behaviour[k, j] = beh
            b = n_sheep + j
            path[k] += math.hypot(
                pos[k, b, 0] - prev_dogs[k, j, 0], pos[k, b, 1] - prev_dogs[k, j, 1]
            )
        all_in = True
        sx, sy = 0.0, 0.0
        for i in range(n_sheep):
            sx += pos[k, i, 0]
            sy += pos[k, i, 1]
            if math.hypot(pos[k, i, 0] - gx, pos[k, i, 1] - gy) > goal_radius:
                all_in = False
        gcm_sum[k] += math.hypot(sx / n_sheep - gx, sy / n_sheep - gy)
        success[k] = all_in
