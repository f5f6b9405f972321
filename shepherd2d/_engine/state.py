"""One episode space's engine state between two steps: :class:`EngineState` and the Python
side of taking it (:func:`capture`) and writing it back (:func:`restore`).

Besides the bodies' positions and velocities, Chipmunk (pymunk 7's Munk2D) keeps

* each body's **bias velocity** (``v_bias``, ``w_bias``): the overlap correction of the
  last sub-step, added to the velocity when the next sub-step integrates positions;
* the **cached arbiters**: per pair of touching shapes, the accumulated contact impulses
  (``jnAcc``, ``jtAcc``) that warm-start the next solve, with the stamp and state that
  decide whether they are applied, and when they are forgotten (after
  ``collision_persistence`` sub-steps), and which of them the last sub-step solved
  (``space->arbiters``);
* the space's **time stamp** and the last sub-step's length (``curr_dt``: a warm start is
  scaled by ``dt / curr_dt``);
* the **broad phase**: the dynamic bounding-box tree (its shape, each leaf's enlarged box
  and stamp) and the pairs it caches per leaf with their collision ids, and the same for
  the static tree.  The tree's shape sets the order in which contacts are found, and the
  solver (Gauss-Seidel) visits the contacts in that order, so two spaces with the same
  bodies and different trees drift apart by rounding.  pymunk's ``Space.copy()`` rebuilds
  the tree (and drops the bias velocities): on ``debie2021`` one episode in eight left
  its original within 500 steps, besides a copy costing ~20 ms.

Body sleeping is off in the world's spaces (``sleep_time_threshold`` is infinite), so
the contact graph and idle times carry nothing; the arbiters' links into the bodies'
contact lists are rebuilt by the next step.  Every collision handler is pymunk's default
(the world registers none), so an arbiter's handler pointers are the same globals in
every space.

pymunk exposes neither the trees nor the bias velocities, so the kernels of
:mod:`.capture` and :mod:`.restore` read and write Chipmunk's structs at the offsets of
:mod:`.layout`.  They run only where :func:`.selfcheck.snapshot_support` says so: a
pymunk release verified for snapshots (:mod:`.support`), numba's JIT on, and the
self-check of the fields they touch and of a round trip that must continue bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .capture import capture_state
from .layout import (
    ARBITER_SIZE,
    BIN_SIZE,
    CONTACT_WORDS,
    H_BODIES,
    H_CONTACTS,
    HEADER,
    HS_BUFFERS,
    N_SCALARS,
    NEED_CONTACT_MEMORY,
    NOT_ITS_SHAPES,
    PAIR_SIZE,
    SC_WHOLE,
    SECTION_WIDTHS,
    SP_ARBITERS,
    SP_BUFFERS,
    SP_CACHED,
    SP_DYNAMIC_SHAPES,
    SP_POOLED_ARBITERS,
    SP_STATIC_SHAPES,
    ST_ARBITERS,
    ST_BINS,
    ST_CODE,
    ST_PAIRS,
    ST_POOL_ROOM,
    ST_SOLVED_ROOM,
    TR_BUFFERS,
    WRITTEN,
)
from .memory import address, engine_block, grow_array, word
from .probe import reference
from .restore import PROBLEMS, VALID, restore_state, validate_state


class SnapshotUnsupportedError(RuntimeError):
    """Exact snapshots are not available here (the reason says why, in one line)."""


if TYPE_CHECKING:
    from ..obstacles import Obstacle
    from ..physics import EpisodeSpace


@dataclass(frozen=True, eq=False)
class EngineState:
    """One space's state between two steps, as raw 64-bit words (bit-exact copies of the
    engine's doubles, stamps and ids) referring to shapes by their place in the
    episode's shape table (its bodies' circles, the walls, then each obstacle's shapes
    in the world's order), packed in one NumPy array: it pickles and compares exactly.
    The properties are views of its sections."""

    data: np.ndarray
    """[1, B, n, P, A, C, 0, 0], then the sections below, one after the other."""
    settings: np.ndarray | None = None
    """The space's solver settings (:data:`SETTINGS`), which a restore puts back: a
    snapshot of a space whose iterations or collision slop were changed by hand continues
    as that space would."""

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The sections: scalars, bodies, nodes, boxes, pairs, a_lists, b_lists,
        arbiters, arb_words, contacts."""
        d = self.data
        n_bodies, n_nodes, n_pairs, n_arb, n_contacts = (
            int(v) for v in d[H_BODIES : H_CONTACTS + 1]
        )
        out = [d[HEADER : HEADER + N_SCALARS]]
        at = HEADER + N_SCALARS
        for rows, width in (
            (n_bodies, SECTION_WIDTHS[0]),
            (n_nodes, SECTION_WIDTHS[1]),
            (n_nodes, SECTION_WIDTHS[2]),
            (n_pairs, SECTION_WIDTHS[3]),
            (n_nodes + 1 + n_pairs, 0),
            (n_nodes + 1 + n_pairs, 0),
            (n_arb, SECTION_WIDTHS[4]),
            (n_arb, SECTION_WIDTHS[5]),
            (n_contacts, SECTION_WIDTHS[6]),
        ):
            size = rows * max(width, 1)
            part = d[at : at + size]
            out.append(part.reshape(rows, width) if width else part)
            at += size
        return tuple(out)

    @property
    def scalars(self) -> np.ndarray:
        """[space stamp, curr_dt, dynamic tree stamp, static tree stamp, dynamic root,
        static root, dynamic nodes, read back whole, arbiters solved last, dynamic tree
        flags, static tree flags]"""
        return self.arrays()[0]

    @property
    def bodies(self) -> np.ndarray:
        """(B, 18) per body: p, v, f, a, w, t, transform, v_bias, w_bias."""
        return self.arrays()[1]

    @property
    def nodes(self) -> np.ndarray:
        """(n, 8) per tree node (the dynamic tree's, then the static tree's, depth first):
        shape index (-1: inner node), parent, child A, child B, stamp, tree, place in the
        tree's leaf array, the body an inner node's leaves share (-1: none; B: the
        static body)."""
        return self.arrays()[2]

    @property
    def pairs(self) -> np.ndarray:
        """(P, 3) each pair the broad phase caches: leaf a, leaf b, collision id (each
        leaf's lists of the pairs it is side a and side b of follow, in order)."""
        return self.arrays()[4]

    @property
    def arbiters(self) -> np.ndarray:
        """(A, 9) each cached arbiter: shapes a and b, contacts, swapped, stamp, state,
        processCollision, place in the last step's list (-1: none), first contact row
        (their e, u, surface_vr, n and contacts follow)."""
        return self.arrays()[7]

    @property
    def contacts(self) -> np.ndarray:
        """(C, 12) the contacts: r1, r2, nMass, tMass, bounce, jnAcc, jtAcc, jBias, bias,
        hash."""
        return self.arrays()[9]

    def same_as(self, other: EngineState) -> bool:
        """Bit for bit the same state."""
        same_settings = (self.settings is None) == (other.settings is None) and (
            self.settings is None or np.array_equal(self.settings, other.settings)
        )
        return (
            self.data.shape == other.data.shape
            and bool(np.array_equal(self.data, other.data))
            and same_settings
        )


SETTINGS = (
    "iterations",
    "gravity_x",
    "gravity_y",
    "damping",
    "idle_speed_threshold",
    "collision_slop",
    "collision_bias",
    "collision_persistence",
)
"""The solver settings of a space an engine state carries, as pymunk's public properties
name them (gravity split in two)."""
_WHOLE_SETTINGS = (0, 7)
"""The places of the settings that are whole numbers (iterations, collision_persistence)."""


def read_settings(space: object) -> np.ndarray:
    """A pymunk space's :data:`SETTINGS`, through its public properties."""
    g = space.gravity  # type: ignore[attr-defined]
    return np.array(
        [
            space.iterations,  # type: ignore[attr-defined]
            g.x,
            g.y,
            space.damping,  # type: ignore[attr-defined]
            space.idle_speed_threshold,  # type: ignore[attr-defined]
            space.collision_slop,  # type: ignore[attr-defined]
            space.collision_bias,  # type: ignore[attr-defined]
            space.collision_persistence,  # type: ignore[attr-defined]
        ],
        dtype=np.float64,
    )


def settings_problem(settings: object) -> str:
    """Why ``settings`` are not a space's solver settings ('' when they are)."""
    if settings is None:
        return ""
    if not (
        isinstance(settings, np.ndarray)
        and settings.dtype == np.float64
        and settings.shape == (len(SETTINGS),)
    ):
        return f"its solver settings are not {len(SETTINGS)} floats"
    if not np.all(np.isfinite(settings)):
        return "its solver settings hold a number that is not finite"
    for i in _WHOLE_SETTINGS:
        if settings[i] != int(settings[i]) or not 0 <= settings[i] <= 2**31 - 1:
            return f"its solver setting {SETTINGS[i]} is not a whole number"
    if settings[0] < 1 or settings[5] < 0 or not 0 < settings[6] <= 1 or settings[3] < 0:
        return "its solver settings are out of the engine's range"
    return ""


def write_settings(space: object, settings: np.ndarray | None) -> None:
    """Put back the :data:`SETTINGS` of a capture (checked by :func:`settings_problem`)."""
    if settings is None:
        return
    space.iterations = int(settings[0])  # type: ignore[attr-defined]
    space.gravity = (float(settings[1]), float(settings[2]))  # type: ignore[attr-defined]
    space.damping = float(settings[3])  # type: ignore[attr-defined]
    space.idle_speed_threshold = float(settings[4])  # type: ignore[attr-defined]
    space.collision_slop = float(settings[5])  # type: ignore[attr-defined]
    space.collision_bias = float(settings[6])  # type: ignore[attr-defined]
    space.collision_persistence = int(settings[7])  # type: ignore[attr-defined]


@dataclass
class _Table:
    """An episode space's shapes and bodies as addresses, in shape-table order."""

    key: tuple[int, ...]
    space: int
    shapes: np.ndarray
    shape_bodies: np.ndarray
    bodies: np.ndarray
    static_body: int
    n_dynamic: int


def space_table(episode: EpisodeSpace, obstacles: Sequence[Obstacle]) -> _Table:
    key = (id(episode.space), episode.revision, *(id(o) for o in obstacles))
    cached = episode.snapshot_table
    if cached is not None and cached.key == key:
        return cached
    shapes = list(episode.circles) + list(episode.walls)
    for obstacle in obstacles:
        shapes += episode.obstacle_shapes[id(obstacle)]
    static = address(episode.space.static_body._body)
    table = _Table(
        key=key,
        space=address(episode.space._space),
        shapes=np.array([address(s._shape) for s in shapes], dtype=np.int64),
        shape_bodies=np.array(
            [
                address(s.body._body) if s.body is not episode.space.static_body else static
                for s in shapes
            ],
            dtype=np.int64,
        ),
        bodies=np.array([address(b._body) for b in episode.bodies], dtype=np.int64),
        static_body=static,
        n_dynamic=len(episode.circles),
    )
    episode.snapshot_table = table
    return table


def capture(episode: EpisodeSpace, obstacles: Sequence[Obstacle]) -> EngineState:
    """The state of ``episode``'s space between two steps (``obstacles``: the world's, in
    order, naming the static shapes); SnapshotUnsupportedError where it cannot be exact.
    Only where :func:`.selfcheck.snapshot_support` said yes (the caller asks it)."""
    if episode.space.threaded:
        raise SnapshotUnsupportedError("snapshot: threaded spaces are not supported")
    table = space_table(episode, obstacles)
    data = capture_state(table.space, table.shapes, table.bodies, table.static_body, reference())
    if data[HEADER + SC_WHOLE] != 1:
        raise SnapshotUnsupportedError(
            "snapshot: the space does not read back whole (it must keep pymunk's default "
            "tree index and collision handlers, and body sleeping off)"
        )
    return EngineState(data, read_settings(episode.space))


_NO_ADDRESSES = np.zeros(0, dtype=np.int64)


def _call_restore(
    episode: EpisodeSpace,
    table: _Table,
    state: EngineState,
    keep: _Keep | None,
    write: bool,
) -> np.ndarray:
    return restore_state(  # type: ignore[no-any-return]
        table.space,
        table.shapes,
        table.shape_bodies,
        table.bodies,
        table.static_body,
        state.data,
        reference(),
        keep.spare_pairs if keep is not None else _NO_ADDRESSES,
        keep.spare_arbiters if keep is not None else _NO_ADDRESSES,
        keep.spare_bins if keep is not None else _NO_ADDRESSES,
        keep.contacts if keep is not None else 0,
        keep.contact_capacity if keep is not None else 0,
        write,
    )


def mismatch(episode: EpisodeSpace, obstacles: Sequence[Obstacle], state: EngineState) -> str:
    """Why ``state`` cannot be written into ``episode`` ('' if it can)."""
    table = space_table(episode, obstacles)
    if int(state.data[H_BODIES]) != table.bodies.shape[0]:
        return f"{int(state.data[H_BODIES])} bodies in the snapshot, {table.bodies.shape[0]} here"
    status = _call_restore(episode, table, state, None, False)
    if status[ST_CODE] == NOT_ITS_SHAPES:
        return "its space's shapes are not the snapshot's (walls, obstacles, bodies)"
    return ""


def raw_tree(space: int, which: int) -> int:
    """The address of a space's dynamic (``which`` 0) or static (1) tree index."""
    return word(space + (SP_DYNAMIC_SHAPES if which == 0 else SP_STATIC_SHAPES))


class _Keep:
    """Where a space's restored contacts live (a block of the engine's memory, see
    :func:`.memory.engine_block`), and the spares a restore found missing: addresses of pairs,
    bins and arbiters handed over from blocks of the engine's memory."""

    def __init__(self) -> None:
        self.contacts = 0
        self.contact_capacity = 0
        self.spare_pairs = _NO_ADDRESSES
        self.spare_bins = _NO_ADDRESSES
        self.spare_arbiters = _NO_ADDRESSES


def shape_count(episode: EpisodeSpace, obstacles: Sequence[Obstacle]) -> int:
    """How many shapes ``episode``'s space holds with ``obstacles`` in it (its circles,
    its walls, each obstacle's pieces), without touching the space."""
    from ..geometry import cached_pieces
    from ..obstacles import CircleObstacle

    pieces = sum(1 if isinstance(o, CircleObstacle) else len(cached_pieces(o)) for o in obstacles)
    return len(episode.circles) + len(episode.walls) + pieces


def problem(episode: EpisodeSpace, obstacles: Sequence[Obstacle], state: object) -> str:
    """Why ``state`` cannot go into ``episode``'s space once it holds ``obstacles`` ('' if
    it can): not an engine state, or a state whose words do not describe a space of these
    shapes (:func:`.restore.validate_state`).  Reads nothing of the space, so it can be
    asked before anything (obstacles included) is changed."""
    if not isinstance(state, EngineState):
        return f"expected an engine state, got {type(state).__name__}"
    why = settings_problem(state.settings)
    if why:
        return why
    data = state.data
    if not (
        isinstance(data, np.ndarray)
        and data.dtype == np.int64
        and data.ndim == 1
        and data.flags.c_contiguous
    ):
        return "its engine state is not a one-dimensional int64 array"
    found = validate_state(
        data, shape_count(episode, obstacles), len(episode.circles), len(episode.bodies)
    )
    if found[0] == VALID:
        return ""
    return f"its engine state is damaged: {PROBLEMS[int(found[0])]} (row {int(found[1])})"


def restore(episode: EpisodeSpace, obstacles: Sequence[Obstacle], state: EngineState) -> None:
    """Write ``state`` into ``episode``'s space (``mismatch`` must have returned '')."""
    table = space_table(episode, obstacles)
    keep = episode.snapshot_memory
    if keep is None:
        keep = episode.snapshot_memory = _Keep()
    for _ in range(4):
        status = _call_restore(episode, table, state, keep, True)
        if status[ST_CODE] == WRITTEN:
            keep.spare_pairs = keep.spare_bins = keep.spare_arbiters = _NO_ADDRESSES
            write_settings(episode.space, state.settings)
            return
        if status[ST_CODE] == NOT_ITS_SHAPES:
            raise ValueError("restore: the space's shapes are not the snapshot's")
        if status[ST_CODE] == NEED_CONTACT_MEMORY:
            capacity = max(64, 2 * int(state.data[H_CONTACTS]))
            keep.contacts = int(
                engine_block(word(table.space + SP_BUFFERS), 1, capacity * 8 * CONTACT_WORDS)[0]
            )
            keep.contact_capacity = capacity
            continue
        _top_up(table, keep, status)
    raise RuntimeError("restore: the engine's pools could not be topped up")


def _top_up(table: _Table, keep: _Keep, needs: np.ndarray) -> None:
    """What a restore found missing: pairs, bins, arbiters (from blocks of the engine's
    memory that it frees with the tree, the arbiter cache and the space), room in the
    pooled-arbiter and solved-arbiter arrays."""
    space = table.space
    if needs[ST_PAIRS]:
        buffers = word(word(space + SP_DYNAMIC_SHAPES) + TR_BUFFERS)
        keep.spare_pairs = engine_block(buffers, int(needs[ST_PAIRS]), PAIR_SIZE)
    if needs[ST_BINS]:
        buffers = word(word(space + SP_CACHED) + HS_BUFFERS)
        keep.spare_bins = engine_block(buffers, int(needs[ST_BINS]), BIN_SIZE)
    if needs[ST_ARBITERS]:
        keep.spare_arbiters = engine_block(
            word(space + SP_BUFFERS), int(needs[ST_ARBITERS]), ARBITER_SIZE
        )
    if needs[ST_POOL_ROOM]:
        grow_array(word(space + SP_POOLED_ARBITERS), int(needs[ST_POOL_ROOM]))
    if needs[ST_SOLVED_ROOM]:
        grow_array(word(space + SP_ARBITERS), int(needs[ST_SOLVED_ROOM]))
