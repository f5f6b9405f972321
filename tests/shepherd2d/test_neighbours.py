"""The cell list gives the pairwise loops' answers, in their order; and the sheep rule
built on it moves large flocks exactly as the pairwise rule does."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from support import ROOT

from shepherd2d.neighbours import CELLS_PER_SHEEP, bin_points, grid_buffers, nearest, within


def _flocks():
    rng = np.random.default_rng(11)
    yield "uniform", rng.uniform(0.0, 60.0, (400, 2))
    yield "tight cluster", rng.normal(250.0, 3.0, (300, 2))
    # two far clusters: a huge bounding box, so the grid must coarsen its cells
    yield (
        "two clusters",
        np.concatenate([rng.normal(20.0, 2.0, (150, 2)), rng.normal(1900.0, 2.0, (150, 2))]),
    )
    yield "one row", np.column_stack([np.linspace(0.0, 90.0, 200), np.full(200, 7.0)])
    pts = rng.uniform(0.0, 30.0, (120, 2))
    pts[10] = pts[11] = pts[12]  # coincident sheep: distance 0 is no neighbour
    yield "coincident", pts


@pytest.mark.parametrize(("name", "pts"), list(_flocks()))
@pytest.mark.parametrize("r", [0.7, 2.0, 5.0])
def test_radius_query_matches_every_pair_in_index_order(name, pts, r):
    n = len(pts)
    cell_of, start, order = grid_buffers(n)
    _, _, h, nx, ny = bin_points(pts, n, r, cell_of, start, order)
    assert h >= r and nx * ny <= CELLS_PER_SHEEP * n + 1
    assert sorted(order.tolist()) == list(range(n))
    out = np.empty(n, dtype=np.int64)
    for i in range(0, n, 7):
        d2 = ((pts[i] - pts) ** 2).sum(axis=1)
        expect = [o for o in range(n) if o != i and 0.0 < d2[o] < r * r]
        m = within(pts, i, r, cell_of, start, order, nx, ny, out)
        assert out[:m].tolist() == expect


@pytest.mark.parametrize(("name", "pts"), list(_flocks()))
@pytest.mark.parametrize("k", [1, 5, 30])
def test_nearest_query_matches_a_sort_of_every_distance(name, pts, k):
    n = len(pts)
    cell_of, start, order = grid_buffers(n)
    x0, y0, h, nx, ny = bin_points(pts, n, 2.0, cell_of, start, order)
    cand_d2, cand_idx, out = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    for i in range(0, n, 11):
        d2 = ((pts[i] - pts) ** 2).sum(axis=1)
        d2[i] = np.inf
        expect = np.argsort(d2, kind="stable")[:k]
        nearest(pts, i, k, x0, y0, h, cell_of, start, order, nx, ny, cand_d2, cand_idx, out)
        got = out[:k]
        # equal distances may come in either order (and a tie at the k-th may pick either
        # sheep); the distances themselves, nearest first, may not differ
        assert np.array_equal(d2[got], d2[expect])
        ranked = np.sort(d2)
        if ranked[k - 1] != ranked[k]:
            assert set(got.tolist()) == set(expect.tolist())


_RUN = """
import json, sys
import numpy as np
import shepherd2d.sheep as sheep
sheep.DIRECT_MAX = int(sys.argv[1])
from shepherd2d.scenario import debie2021
from shepherd2d.world import World
from policies import StrombomPolicy
base = debie2021()
sc = base.replace(n_sheep=80, goal_radius=120.0, max_steps=4,
                  model=base.model.__class__(**{**base.model.__dict__,
                                               "n_neighbours": int(sys.argv[2])}))
w = World(sc, [3])
pol = StrombomPolicy()
# a packed, jittered lattice (about a dozen sheep within r_a of each, so the order of
# the repulsion sums matters) with the dog beside it: every term of the rule acts
rng = np.random.default_rng(5)
grid = np.array([(i * 1.15, j * 1.15) for i in range(10) for j in range(8)])
sheep_xy = 200.0 + grid + rng.uniform(-0.05, 0.05, grid.shape)
w.set_state(0, sheep=sheep_xy, dogs=np.array([[190.0, 195.0]]))
while not w.done:
    w.step(pol(w.observe()))
print(json.dumps(w.pos.tolist()))
"""


@pytest.mark.slow
@pytest.mark.parametrize("n_neighbours", [0, 6])
def test_the_grid_path_moves_the_flock_exactly_as_the_pairwise_path(n_neighbours):
    """The sheep kernel, run as Python (numba off) so that its size switch can be moved:
    80 sheep through the grid and through every pair give the very same positions."""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": str(ROOT)}

    def run(direct_max: int) -> list:
        proc = subprocess.run(
            [sys.executable, "-c", _RUN, str(direct_max), str(n_neighbours)],
            capture_output=True,
            text=True,
            env=env,
            check=True,
            timeout=600,
        )
        return json.loads(proc.stdout)

    assert run(64) == run(10**9)
