"""Exact snapshots of a world's episodes (:meth:`World.snapshot`, :meth:`World.restore`).

A :class:`WorldSnapshot` holds everything that decides the future of the episodes it was
taken of: per episode the world's arrays (:data:`EPISODE_ARRAYS`: positions, headings,
random streams, behaviours and targets, the perception drawn for this step, counters and
metric accumulators, done flags), its seed and its pymunk space's state between steps
(:mod:`._engine.state`: velocities, bias velocities, cached contacts, the broad phase);
and what the world holds for the whole batch: its step counter, whether this step's
perception was drawn, its scenario and kernel parameters (noise levels), the obstacles
present (in order) and those still to drop.

Restoring is exact: an episode restored into a slot continues bit for bit as the
episode it was taken of, given the same decisions.  Obstacles are the world's, not an
episode's, so:

* restoring into **every slot** of a world (a whole-world restore) also restores the
  world's part: step counter, noise levels, obstacles present and pending (obstacles
  that dropped since are taken out again, ones that were taken out are put back);
* restoring into **some slots** requires the world's part to match the snapshot's
  already: the same scenario and noise levels, the same obstacles present and pending,
  and, while an obstacle is still to drop, the same step counter (drop times count the
  world's steps).  Anything else is refused with a ValueError naming the difference,
  before anything changes.

A restore into some slots keeps the world's one perception per step consistent: where
the world has not drawn this step's perception yet, it draws it for the other episodes
first (what their next ``observe`` would draw, from the same streams); where the
snapshot had not, it draws it for the restored episodes from their own streams.  At a
step where an obstacle is due to drop, whether a perception comes before or after the
drop is the caller's order (``observe`` then ``step``, or ``step`` alone), so a restore
that would have to draw one there is refused.

The snapshot is plain data (NumPy arrays, the scenario and obstacles, ints and bools):
it pickles, and unpickled into another process it restores into a world built from the
same scenario.
"""

from __future__ import annotations

import dataclasses
import operator
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ._engine import state as engine_state
from ._engine.selfcheck import SnapshotUnsupportedError, snapshot_support
from ._engine.state import EngineState
from .episode_state import gather_rows, row_offsets, scatter_rows
from .obstacles import Obstacle
from .scenario import Scenario

if TYPE_CHECKING:
    from .world import World

__all__ = ["EPISODE_ARRAYS", "SnapshotUnsupportedError", "WorldSnapshot", "snapshot_support"]

EPISODE_ARRAYS = (
    "pos",
    "heading",
    "rng",
    "active",
    "behaviour",
    "target",
    "waypoint",
    "_perceived",
    "_gcm",
    "_furthest",
    "_d_gcm_goal",
    "_d_far_gcm",
    "success",
    "steps",
    "counts",
    "switches",
    "path",
    "gcm_sum",
    "stalled",
    "last_behaviour",
    "bound_steps",
    "_disp",
)
"""The world's per-episode arrays (first axis: the episode) a snapshot copies."""
SCRATCH_ARRAYS = ("_moved", "_no_turn", "_substeps", "_trial")
"""Per-episode arrays that carry nothing from one step to the next (each step rewrites
them before reading them)."""

LOCAL_ARRAYS = ("_io_table",)
"""Per-episode arrays that describe the world's own objects, not an episode's state: the
addresses of each slot's space and buffers (a restore writes into those spaces and keeps
them, so the addresses stay right)."""

_NOISE = ("actuation_noise", "perception_noise")


@dataclass(frozen=True, eq=False)
class WorldSnapshot:
    """The state of some episodes of a :class:`World` and of the world around them.

    Opaque to callers: take one with ``world.snapshot()``, give it to ``world.restore``.
    It pickles (NumPy arrays, the scenario and obstacles, plain numbers)."""

    episodes: tuple[int, ...]
    """The slots it was taken of."""
    seeds: tuple[int, ...]
    n_sheep: int
    n_dogs: int
    scenario: Scenario
    params: np.ndarray
    t: int
    observed: bool
    """The perception of step ``t`` had been drawn."""
    obstacles: tuple[Obstacle, ...]
    pending: tuple[Obstacle, ...]
    packed: np.ndarray
    """(episodes, bytes) uint8: each episode's row of every :data:`EPISODE_ARRAYS` array,
    one after the other as ``layout`` says."""
    layout: tuple[tuple[str, str, tuple[int, ...], int], ...]
    """Per array of :data:`EPISODE_ARRAYS`: name, dtype, the shape of one episode's row,
    its byte offset in a packed row."""
    engines: tuple[EngineState, ...]
    _terrain: Any = field(default=None, repr=False, compare=False)
    """The source world's planner geometry, route and terrain for ``obstacles`` (not
    pickled: rebuilt where they are missing)."""

    def __getstate__(self) -> dict[str, Any]:
        state = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        state["_terrain"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return len(self.episodes)

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        """The per-episode arrays by name (views into ``packed``), as the world holds them."""
        out = {}
        for name, dtype, shape, offset in self.layout:
            nbytes = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
            block = self.packed[:, offset : offset + nbytes].view(dtype)
            out[name] = block.reshape((len(self), *shape))
        return out


# ---------------------------------------------------------------------- checks


def _slots(
    name: str, values: Sequence[int] | None, count: int, default: Sequence[int]
) -> list[int]:
    """``values`` as a list of distinct episode slots of a world of ``count``, or a
    ValueError naming ``name``."""
    if values is None:
        values = default
    if isinstance(values, int | np.integer) and not isinstance(values, bool):
        raise ValueError(f"{name}: expected a list of episode slots, got {values!r}")
    chosen = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | np.integer):
            raise ValueError(f"{name}: expected whole numbers, got {v!r}")
        if not 0 <= v < count:
            raise ValueError(f"{name}: expected slots 0..{count - 1}, got {int(v)}")
        chosen.append(int(v))
    if not chosen:
        raise ValueError(f"{name}: name at least one episode")
    if len(set(chosen)) != len(chosen):
        raise ValueError(f"{name}: a slot is listed twice")
    return chosen


def _same_obstacles(a: Sequence[Obstacle], b: Sequence[Obstacle]) -> bool:
    return len(a) == len(b) and all(x is y or x == y for x, y in zip(a, b, strict=True))


def _rows(chosen: list[int]) -> slice | np.ndarray:
    """Index of the rows ``chosen``: a slice where they are consecutive (cheaper)."""
    first = chosen[0]
    if chosen == list(range(first, first + len(chosen))):
        return slice(first, first + len(chosen))
    return np.array(chosen, dtype=np.int64)


def _without_noise(scenario: Scenario) -> Scenario:
    return dataclasses.replace(scenario, name="", actuation_noise=0.0, perception_noise=0.0)


_EPISODE_ARRAYS_OF = operator.attrgetter(*EPISODE_ARRAYS)
"""``world`` -> the tuple of its :data:`EPISODE_ARRAYS` (one C call)."""


@dataclass(frozen=True, eq=False)
class _Packing:
    """A world's :data:`EPISODE_ARRAYS` as byte views of one row per episode, for
    :func:`.episode_state.gather_rows` and :func:`.episode_state.scatter_rows`."""

    arrays: tuple[np.ndarray, ...]
    """The world's arrays it was made for (a rebound attribute makes a new packing)."""
    views: tuple[np.ndarray, ...]
    offsets: np.ndarray
    """Byte offset of each view in a packed row (:func:`.episode_state.row_offsets`)."""
    layout: tuple[tuple[str, str, tuple[int, ...], int], ...]
    width: int


def _packing(world: World) -> _Packing:
    """The packing of ``world``'s per-episode arrays, made once and kept while the world
    holds the same array objects."""
    current = _EPISODE_ARRAYS_OF(world)
    cached: _Packing | None = getattr(world, "_packing", None)
    if cached is not None and all(map(operator.is_, cached.arrays, current)):
        return cached
    k = world.n_episodes
    views = []
    for name, array in zip(EPISODE_ARRAYS, current, strict=True):
        if not (isinstance(array, np.ndarray) and array.shape[:1] == (k,)):
            raise ValueError(f"snapshot: world.{name} is not an array with one row per episode")
        if not array.flags.c_contiguous:
            raise ValueError(f"snapshot: world.{name} is not C-contiguous")
        views.append(array.reshape(k, -1).view(np.uint8))
    offsets, width = row_offsets([v.shape[1] for v in views])
    layout = tuple(
        (name, a.dtype.str, tuple(a.shape[1:]), int(at))
        for name, a, at in zip(EPISODE_ARRAYS, current, offsets, strict=True)
    )
    packing = _Packing(
        arrays=current, views=tuple(views), offsets=offsets, layout=layout, width=width
    )
    world._packing = packing  # type: ignore[attr-defined]
    return packing


# ---------------------------------------------------------------------- take and restore


def take(world: World, episodes: Sequence[int] | None = None) -> WorldSnapshot:
    """``world.snapshot(episodes)``."""
    chosen = _slots("episodes", episodes, world.n_episodes, range(world.n_episodes))
    ok, reason = snapshot_support()
    if not ok:
        raise SnapshotUnsupportedError(f"snapshot: {reason}")
    packing = _packing(world)
    packed = np.empty((len(chosen), packing.width), dtype=np.uint8)
    gather_rows(packing.views, packing.offsets, np.array(chosen, dtype=np.int64), packed)
    engines = tuple(engine_state.capture(world._episodes[e], world.obstacles) for e in chosen)
    return WorldSnapshot(
        episodes=tuple(chosen),
        seeds=tuple(world.seeds[e] for e in chosen),
        n_sheep=world.n_sheep,
        n_dogs=world.n_dogs,
        scenario=world.scenario,
        params=world.params.copy(),
        t=world.t,
        observed=world._observed_at == world.t and world._observation is not None,
        obstacles=tuple(world.obstacles),
        pending=tuple(world._pending),
        packed=packed,
        layout=packing.layout,
        engines=engines,
        _terrain=(world._geometry, world._route, world._terrain),
    )


def _check(
    world: World, snap: WorldSnapshot, into: list[int], whole: bool, packing: _Packing
) -> None:
    """A ValueError naming why ``snap`` cannot go into ``into`` (nothing changed)."""
    if snap.n_sheep != world.n_sheep or snap.n_dogs != world.n_dogs:
        raise ValueError(
            f"restore: the snapshot has {snap.n_sheep} sheep and {snap.n_dogs} dogs, "
            f"the world {world.n_sheep} and {world.n_dogs}"
        )
    if snap.layout != packing.layout:
        raise ValueError("restore: the snapshot's bodies do not match the world's")
    if whole:
        if _without_noise(snap.scenario) != _without_noise(world.scenario):
            raise ValueError("restore: the snapshot was taken of another scenario")
        return
    same_scenario = snap.scenario is world.scenario or snap.scenario == world.scenario
    if not same_scenario or snap.params.tobytes() != world.params.tobytes():
        raise ValueError(
            "restore: into some slots needs the world's scenario and noise levels to be "
            "the snapshot's (restore into every slot to bring them back)"
        )
    if not _same_obstacles(snap.obstacles, world.obstacles):
        raise ValueError(
            "restore: into some slots needs the world's obstacles to be the snapshot's "
            f"({len(world.obstacles)} present, the snapshot {len(snap.obstacles)}; "
            "restore into every slot to bring them back)"
        )
    if not _same_obstacles(snap.pending, world._pending) or (snap.pending and snap.t != world.t):
        raise ValueError(
            "restore: into some slots needs the same obstacles still to drop, at the same "
            f"step (world step {world.t}, the snapshot's {snap.t})"
        )
    observed = world._observed_at == world.t and world._observation is not None
    due = bool(world._pending) and world._pending[0].appear_at <= world.t
    if due and not (observed and snap.observed):
        raise ValueError(
            f"restore: an obstacle drops at this step ({world.t}) and its perception is not "
            "drawn yet (before or after the drop is the caller's order); restore into every "
            "slot, or once the step is observed or taken"
        )
    if len(into) == 1:
        return  # the engine's own check comes first, before anything is written
    for k, e in enumerate(into):
        why = engine_state.mismatch(
            world._episodes[e], world.obstacles, snap.engines[k if len(snap) > 1 else 0]
        )
        if why:
            raise ValueError(f"restore: slot {e}: {why}")


def _set_obstacles(world: World, snap: WorldSnapshot) -> None:
    """The snapshot's obstacles (present and pending) in the world and its spaces."""
    world._pending = list(snap.pending)
    if _same_obstacles(snap.obstacles, world.obstacles):
        return
    for obstacle in world.obstacles:
        for episode in world._episodes:
            episode.remove_obstacle(obstacle)
    world.obstacles = list(snap.obstacles)
    for obstacle in world.obstacles:
        for episode in world._episodes:
            episode.add_obstacle(obstacle)
    if snap._terrain is not None:
        world._geometry, world._route, world._terrain = snap._terrain
    else:
        world._set_geometry()


def restore(world: World, snap: WorldSnapshot, into: Sequence[int] | None = None) -> None:
    """``world.restore(snapshot, into)``."""
    if not isinstance(snap, WorldSnapshot):
        raise TypeError(f"restore: expected a WorldSnapshot, got {type(snap).__name__}")
    ok, reason = snapshot_support()
    if not ok:
        raise SnapshotUnsupportedError(f"restore: {reason}")
    slots = _slots("into", into, world.n_episodes, snap.episodes)
    if len(snap) != 1 and len(slots) != len(snap):
        raise ValueError(
            f"into: {len(slots)} slots for a snapshot of {len(snap)} episodes "
            "(a snapshot of one episode goes into any number)"
        )
    whole = len(slots) == world.n_episodes
    packing = _packing(world)
    _check(world, snap, slots, whole, packing)
    pick = [0] * len(slots) if len(snap) == 1 else list(range(len(slots)))
    rows = _rows(slots)
    if whole:
        _set_obstacles(world, snap)
        world.t = snap.t
        world.scenario = snap.scenario
        world.params[:] = snap.params
    elif world._observed_at != world.t or world._observation is None:
        world.observe()  # the other episodes' perception of this step, drawn before any change
    for k, e in enumerate(slots):
        engine_state.restore(world._episodes[e], world.obstacles, snap.engines[pick[k]])
        world.seeds[e] = snap.seeds[pick[k]]
    scatter_rows(
        packing.views,
        packing.offsets,
        np.array(slots, dtype=np.int64),
        snap.packed,
        np.array(pick, dtype=np.int64),
    )
    # Re-read the positions: the bulk I/O keeps the last read as the start of the next
    # step (the contact trial puts the bodies back there).
    world._read_positions(slots)
    if whole and not snap.observed:
        world._observed_at, world._observation = -1, None
        return
    if not snap.observed:  # their perception of this step, from their own streams
        fresh = np.zeros(world.n_episodes, dtype=np.bool_)
        fresh[rows] = world.active[rows]
        world._perceive(world.rng, fresh)
    world._observed_at = world.t
    world._observation = world._snapshot()
