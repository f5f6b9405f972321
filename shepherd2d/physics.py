"""Stage 4, physics: the pymunk spaces, sub-steps and hard static geometry.

Each episode has its own ``pymunk.Space`` (built by :class:`EpisodeSpace`) with static
segment walls, static obstacle shapes and one dynamic circle body per sheep and dog.
A step's desired displacements are written as velocities (one step lasts one time
unit, so a displacement per step is a velocity: an impulse m * dv) and the engine
integrates them in sub-steps, resolving contacts between bodies.  Static geometry is
hard: after the step any body the soft contacts let sink into a wall or obstacle is
put back (:func:`enforce_bounds`).

Bulk I/O (positions out, velocities in, the sub-steps) goes through :class:`SpaceIO` of
the engine room (:mod:`._engine.bulk_io`): on the pymunk releases verified for it, a fast
path through pymunk's private cffi objects and, for a whole world, one compiled call
(:func:`advance_spaces`); anywhere else the public API, with the same results, slower.
The two switches below choose between them.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
import pymunk
import pymunk.batch as pmb

from ._engine import support
from ._engine.bulk_io import (
    C_FUNCTIONS,
    FAST_AVAILABLE,
    IO_COLUMNS,
    SpaceIO,
    advance_spaces,
    fast_path_allowed,
)
from .compiled import jit
from .geometry import admissible_at, admitted, cached_pieces, keep_out_from
from .kernel_params import P_DOG_R, P_SHEEP_R, P_SIZE
from .obstacles import CircleObstacle, Obstacle
from .terrain import Terrain

__all__ = [
    "COMPILED",
    "CONTACT_MARGIN",
    "C_FUNCTIONS",
    "FAST",
    "FAST_AVAILABLE",
    "FAST_REASON",
    "IO_COLUMNS",
    "VERIFIED_PYMUNK",
    "WALL_THICKNESS",
    "EpisodeSpace",
    "SpaceIO",
    "advance_spaces",
    "decide_path",
    "enforce_bounds",
    "fast_path_allowed",
    "io_path",
    "plan_substeps",
]

VERIFIED_PYMUNK: tuple[str, ...] = support.verified("fast_io")
"""pymunk versions on which the fast path was run against the public API and gave
bit-identical trajectories and metrics (the ``fast_io`` column of
:data:`._engine.support.PYMUNK_SUPPORT`, the one table)."""


def decide_path() -> tuple[bool, str]:
    """The start-up choice for the installed pymunk (tests call it again after
    patching ``pymunk.version``, to run the choice an unverified release would get)."""
    return fast_path_allowed(pymunk.version, FAST_AVAILABLE)


FAST, FAST_REASON = decide_path()
"""``FAST``: new spaces use the fast path (module-level switch, read when a space gets its
I/O; tests and the benchmark flip it to compare both paths).  ``FAST_REASON``: why the
start-up choice was made."""

COMPILED = not numba.config.DISABLE_JIT
"""Worlds whose spaces are all on the fast path step them in one compiled call
(:func:`advance_spaces`) rather than a Python loop over :meth:`SpaceIO.advance`: the same
C calls, bit for bit.  A module-level switch read when a world (or a restarted episode)
gets its spaces; tests and ``bench --io`` flip it to compare the two.  Off when numba's JIT
is (``NUMBA_DISABLE_JIT=1``): the C calls go through intrinsics, which only compiled code
can run."""


def io_path() -> str:
    """The bulk-I/O path new spaces get and why, as ``python -m shepherd2d bench`` prints it."""
    if FAST and FAST_AVAILABLE:
        return f"fast ({FAST_REASON})"
    if decide_path()[0]:  # allowed, but ``FAST`` was switched off by hand
        return "public API (FAST switched off)"
    return f"public API ({FAST_REASON})"


WALL_THICKNESS = 10.0
"""Half-thickness of the static wall segments (m); far more than any sub-step's travel."""
CONTACT_MARGIN = 0.05
"""Bodies closer than their radii plus this (m) count as touching for the contact trial."""


def _frictionless(shape: pymunk.Shape) -> pymunk.Shape:
    shape.friction = 0.0
    shape.elasticity = 0.0
    return shape


class EpisodeSpace:
    """One episode's pymunk space: walls, bodies (sheep, then dogs) and obstacle shapes."""

    def __init__(
        self,
        *,
        size: float,
        solver_iterations: int,
        bodies: list[tuple[np.ndarray, float, float]],
    ) -> None:
        """``bodies``: (position, radius, mass) of every sheep, then every dog."""
        self.space = space = pymunk.Space()
        space.iterations = solver_iterations
        w = WALL_THICKNESS
        lo, hi = -2 * w, size + 2 * w  # segments overlap at the corners: no gap to slip out
        walls = (
            ((lo, -w), (hi, -w)),
            ((size + w, lo), (size + w, hi)),
            ((hi, size + w), (lo, size + w)),
            ((-w, hi), (-w, lo)),
        )
        self.walls: list[pymunk.Shape] = []
        for a, b in walls:
            self.walls.append(_frictionless(pymunk.Segment(space.static_body, a, b, w)))
            space.add(self.walls[-1])
        self.bodies: list[pymunk.Body] = []
        self.circles: list[pymunk.Shape] = []
        for position, radius, mass in bodies:
            body = pymunk.Body(mass, math.inf)
            body.position = (float(position[0]), float(position[1]))
            self.circles.append(_frictionless(pymunk.Circle(body, radius)))
            space.add(body, self.circles[-1])
            self.bodies.append(body)
        self.obstacle_shapes: dict[int, list[pymunk.Shape]] = {}
        self.revision = 0
        """Counts changes to the obstacle shapes (a snapshot's table of shapes keys on it)."""
        self.io: SpaceIO | None = None
        self.snapshot_table: Any = None
        """The engine room's table of this space's addresses (built by the first snapshot or
        restore, rebuilt when ``revision`` changes)."""
        self.snapshot_memory: Any = None
        """Engine memory a restore handed this space (contacts, spare objects)."""

    def record_count(self) -> int:
        """Body records pymunk's batch API reports for this space (dynamic + static)."""
        buf = pmb.Buffer()
        pmb.get_space_bodies(self.space, pmb.BodyFields.POSITION, buf)
        return len(np.frombuffer(buf.float_buf())) // 2

    def attach_io(self, velocities: np.ndarray) -> SpaceIO:
        """Bulk I/O writing velocities from the caller's (R, 2) array."""
        self.io = SpaceIO(self.space, velocities, fast=FAST)
        return self.io

    def add_obstacle(self, obstacle: Obstacle) -> None:
        shapes: list[pymunk.Shape] = []
        body = self.space.static_body
        if isinstance(obstacle, CircleObstacle):
            shapes.append(pymunk.Circle(body, obstacle.radius, obstacle.center))
        else:
            shapes.extend(pymunk.Poly(body, piece) for piece in cached_pieces(obstacle))
        self.space.add(*(_frictionless(s) for s in shapes))
        self.obstacle_shapes[id(obstacle)] = shapes
        self.revision += 1

    def remove_obstacle(self, obstacle: Obstacle) -> None:
        self.space.remove(*self.obstacle_shapes.pop(id(obstacle)))
        self.revision += 1

    def place(self, index: int, position: np.ndarray, *, stop: bool = False) -> None:
        """Move body ``index`` to ``position`` (and zero its velocity when ``stop``)."""
        body = self.bodies[index]
        body.position = (float(position[0]), float(position[1]))
        if stop:
            body.velocity = (0.0, 0.0)


@jit(inline="always")
def _touches(
    xs: np.ndarray, ys: np.ndarray, a: int, b: int, n_sheep: int, sheep_r: float, dog_r: float
) -> bool:
    reach = (sheep_r if a < n_sheep else dog_r) + (sheep_r if b < n_sheep else dog_r)
    reach += CONTACT_MARGIN
    dx, dy = xs[b] - xs[a], ys[b] - ys[a]
    return dx * dx + dy * dy < reach * reach


@jit()
def plan_substeps(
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
    contact trial step needed; static geometry is already kept out by the kernels)."""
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


@jit()
def enforce_bounds(
    pos: np.ndarray,
    start: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    active: np.ndarray,
    terrain: Terrain,
    moved: np.ndarray,
) -> int:
    """Put back any body the engine's soft contacts let sink into a wall or obstacle.

    Chipmunk resolves overlaps gradually (and a crowd can shove a body into a wall),
    so after each step bodies are projected onto the admissible region
    (:func:`.geometry.keep_out_from`, never further than from where the body started the
    step, ``start``), or left where it started where the projected spot is taken by
    another body; ``moved[k, b]`` marks the ones whose positions must be written back.
    Returns how many moved.
    """
    geo = terrain.geometry
    size, sheep_r, dog_r = prm[P_SIZE], prm[P_SHEEP_R], prm[P_DOG_R]
    s_clear, s_cell = geo.clear, geo.clear_cell
    open_field = geo.circles.shape[0] == 0 and geo.outline_start.shape[0] <= 1
    count = 0
    for k in range(pos.shape[0]):
        if not active[k]:
            continue
        for b in range(n_sheep + n_dogs):
            radius = sheep_r if b < n_sheep else dog_r
            x, y = pos[k, b, 0], pos[k, b, 1]
            if open_field:
                if radius <= x <= size - radius and radius <= y <= size - radius:
                    continue
            elif admitted(s_clear, s_cell, x, y, radius, size):
                continue
            sx, sy = start[k, b, 0], start[k, b, 1]
            qx, qy = keep_out_from(x, y, sx, sy, radius, size, geo)
            # Bodies a crowd shoved into the same pocket are put back onto the same spot;
            # stacked, the next step's contacts would fling them apart.  A body whose spot
            # is taken stays where it started the step instead, where that overlaps less.
            depth = _overlap(pos, k, b, qx, qy, n_sheep, n_dogs, sheep_r, dog_r)
            stacked = depth > CONTACT_MARGIN and (sx != qx or sy != qy)
            if (
                stacked
                and _overlap(pos, k, b, sx, sy, n_sheep, n_dogs, sheep_r, dog_r) < depth
                and admissible_at(sx, sy, radius, size, geo)
            ):
                qx, qy = sx, sy
            if qx != x or qy != y:
                pos[k, b, 0], pos[k, b, 1] = qx, qy
                moved[k, b] = True
                count += 1
    return count


@jit(inline="always")
def _overlap(
    pos: np.ndarray,
    k: int,
    b: int,
    x: float,
    y: float,
    n_sheep: int,
    n_dogs: int,
    sheep_r: float,
    dog_r: float,
) -> float:
    """How deep body ``b`` of episode ``k`` at (x, y) would reach into the deepest other
    body of its episode (0 or less: into none)."""
    r = sheep_r if b < n_sheep else dog_r
    deepest = -math.inf
    for c in range(n_sheep + n_dogs):
        if c == b:
            continue
        reach = r + (sheep_r if c < n_sheep else dog_r)
        depth = reach - math.hypot(pos[k, c, 0] - x, pos[k, c, 1] - y)
        if depth > deepest:
            deepest = depth
    return deepest
