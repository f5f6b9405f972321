"""Neighbour queries over one episode's flock in O(N): a uniform grid (cell list).

The sheep rule asks every sheep for the others closer than r_a and, when n < N - 1, for
its n nearest neighbours.  Done pair by pair that is O(N^2) a step: 20x the sheep cost
400x the time.  Here the sheep are binned once a step into square cells no smaller than
the query radius, laid over the flock's bounding box (never more than about
``CELLS_PER_SHEEP`` cells per sheep, so a scattered flock gets larger cells, not more of
them); a radius query then visits the 3 x 3 cells around a sheep, and a nearest-neighbour
query grows a square of cells ring by ring until no cell outside can hold a nearer sheep.

Both return their answers in the order the pairwise loops produced them -- neighbours by
index, nearest by distance -- so the sums built from them are the very same floats.
"""

from __future__ import annotations

import numpy as np

from .compiled import jit

CELLS_PER_SHEEP = 2
"""Upper bound on grid cells per sheep (the grid's memory and set-up stay O(N))."""


@jit()
def bin_points(
    pos: np.ndarray,
    n: int,
    min_cell: float,
    cell_of: np.ndarray,
    start: np.ndarray,
    order: np.ndarray,
) -> tuple[float, float, float, int, int]:
    """Bin the first ``n`` rows of ``pos`` into a grid of cells of side h >= ``min_cell``.

    Fills ``cell_of`` (n,), ``start`` (cells + 1: where each cell's points begin in
    ``order``) and ``order`` (n: point indices by cell, ascending within a cell); returns
    (x0, y0, h, nx, ny).  ``start`` must hold CELLS_PER_SHEEP * n + 2 entries."""
    x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
    for i in range(n):
        x0 = min(x0, pos[i, 0])
        x1 = max(x1, pos[i, 0])
        y0 = min(y0, pos[i, 1])
        y1 = max(y1, pos[i, 1])
    h = max(min_cell, 1e-9)
    budget = CELLS_PER_SHEEP * n + 1
    while (int((x1 - x0) / h) + 1) * (int((y1 - y0) / h) + 1) > budget:
        h *= 1.5
    nx, ny = int((x1 - x0) / h) + 1, int((y1 - y0) / h) + 1
    cells = nx * ny
    start[: cells + 1] = 0
    for i in range(n):
        c = min(ny - 1, int((pos[i, 1] - y0) / h)) * nx + min(nx - 1, int((pos[i, 0] - x0) / h))
        cell_of[i] = c
        start[c + 1] += 1
    for c in range(cells):
        start[c + 1] += start[c]
    fill = start[:cells].copy()
    for i in range(n):  # ascending i: each cell's points stay in index order
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    return x0, y0, h, nx, ny


@jit()
def within(
    pos: np.ndarray,
    i: int,
    r: float,
    cell_of: np.ndarray,
    start: np.ndarray,
    order: np.ndarray,
    nx: int,
    ny: int,
    out: np.ndarray,
) -> int:
    """Indices o != i with 0 < |p_o - p_i|^2 < r^2 into ``out``, ascending; returns how
    many.  Needs cells of side >= r (as :func:`bin_points` made them for r)."""
    xi, yi = pos[i, 0], pos[i, 1]
    ci = cell_of[i]
    cx, cy = ci % nx, ci // nx
    m = 0
    for gy in range(max(0, cy - 1), min(ny, cy + 2)):
        for gx in range(max(0, cx - 1), min(nx, cx + 2)):
            c = gy * nx + gx
            for q in range(start[c], start[c + 1]):
                o = order[q]
                if o == i:
                    continue
                dx, dy = xi - pos[o, 0], yi - pos[o, 1]
                d2 = dx * dx + dy * dy
                if d2 < r * r and d2 > 0.0:
                    out[m] = o
                    m += 1
    # insertion sort: a handful of neighbours, already in runs of ascending index
    for a in range(1, m):
        v = out[a]
        b = a - 1
        while b >= 0 and out[b] > v:
            out[b + 1] = out[b]
            b -= 1
        out[b + 1] = v
    return m


@jit()
def nearest(
    pos: np.ndarray,
    i: int,
    k: int,
    x0: float,
    y0: float,
    h: float,
    cell_of: np.ndarray,
    start: np.ndarray,
    order: np.ndarray,
    nx: int,
    ny: int,
    cand_d2: np.ndarray,
    cand_idx: np.ndarray,
    out: np.ndarray,
) -> int:
    """The ``k`` sheep nearest to sheep i (i itself excluded) into ``out[:k]``, nearest
    first (as an argsort of all squared distances orders them; k <= n - 1); returns the
    number of candidates examined.  ``cand_*`` must hold n entries."""
    xi, yi = pos[i, 0], pos[i, 1]
    ci = cell_of[i]
    cx, cy = ci % nx, ci // nx
    m = 0
    ring = 0
    while True:
        # the cells at Chebyshev distance ``ring`` from sheep i's cell
        for gy in range(cy - ring, cy + ring + 1):
            if gy < 0 or gy >= ny:
                continue
            edge_row = gy == cy - ring or gy == cy + ring
            step = 1 if edge_row else 2 * ring
            gx = cx - ring
            while gx <= cx + ring:
                if 0 <= gx < nx:
                    c = gy * nx + gx
                    for q in range(start[c], start[c + 1]):
                        o = order[q]
                        if o != i:
                            dx, dy = xi - pos[o, 0], yi - pos[o, 1]
                            cand_d2[m] = dx * dx + dy * dy
                            cand_idx[m] = o
                            m += 1
                gx += step if step > 0 else 1
        covers_all = (
            cx - ring <= 0 and cy - ring <= 0 and cx + ring >= nx - 1 and cy + ring >= ny - 1
        )
        if m >= k:
            # every sheep outside the square searched lies farther than ``reach`` from i
            reach = min(
                xi - (x0 + (cx - ring) * h),
                (x0 + (cx + ring + 1) * h) - xi,
                yi - (y0 + (cy - ring) * h),
                (y0 + (cy + ring + 1) * h) - yi,
            )
            order_m = np.argsort(cand_d2[:m])
            kth = cand_d2[order_m[k - 1]]
            if covers_all or (reach > 0.0 and kth < reach * reach):
                for q in range(k):
                    out[q] = cand_idx[order_m[q]]
                return m
        elif covers_all:
            for q in range(m):
                out[q] = cand_idx[q]
            return m
        ring += 1


@jit()
def grid_buffers(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """cell_of, start, order arrays for a flock of n (see :func:`bin_points`)."""
    return (
        np.empty(n, dtype=np.int64),
        np.empty(CELLS_PER_SHEEP * n + 2, dtype=np.int64),
        np.empty(n, dtype=np.int64),
    )
