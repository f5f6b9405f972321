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

The world takes and restores them (:meth:`World.snapshot`, :meth:`World.restore`); this
module holds the data and the checks, which see the world only through the values handed
to them.

The snapshot is plain data (NumPy arrays, the scenario and obstacles, ints and bools):
it pickles, and unpickled into another process it restores into a world built from the
same scenario.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ._engine import state as engine_state
from ._engine.selfcheck import SnapshotUnsupportedError, snapshot_support
from ._engine.state import EngineState
from .episode_state import EPISODE_STATE, captured
from .geometry import ObstacleGeometry
from .obstacles import Obstacle
from .scenario import Scenario

if TYPE_CHECKING:
    from .physics import EpisodeSpace

__all__ = [
    "EPISODE_ARRAYS",
    "LOCAL_ARRAYS",
    "SCRATCH_ARRAYS",
    "SnapshotUnsupportedError",
    "WorldSnapshot",
    "snapshot_support",
]

EPISODE_ARRAYS: tuple[str, ...] = captured()
"""The world's per-episode arrays a snapshot copies (``captured`` in
:data:`.episode_state.EPISODE_STATE`, the one declaration)."""
SCRATCH_ARRAYS: tuple[str, ...] = tuple(a.name for a in EPISODE_STATE if a.kind == "scratch")
"""Per-episode arrays that carry nothing from one step to the next."""
LOCAL_ARRAYS: tuple[str, ...] = tuple(a.name for a in EPISODE_STATE if a.kind == "local")
"""Per-episode arrays that describe the world's own objects, not an episode's state."""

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
    """(episodes, bytes) uint8: each episode's row of every captured array
    (:data:`EPISODE_ARRAYS`), one after the other as ``layout`` says."""
    layout: tuple[tuple[str, str, tuple[int, ...], int], ...]
    """Per captured array: name, dtype, the shape of one episode's row, its byte offset in
    a packed row."""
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


def supported(what: str) -> None:
    """A :class:`SnapshotUnsupportedError` (``what``: the operation) where exact snapshots
    cannot run here."""
    ok, reason = snapshot_support()
    if not ok:
        raise SnapshotUnsupportedError(f"{what}: {reason}")


def chosen_slots(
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


def same_obstacles(a: Sequence[Obstacle], b: Sequence[Obstacle]) -> bool:
    return len(a) == len(b) and all(x is y or x == y for x, y in zip(a, b, strict=True))


def _without_noise(scenario: Scenario) -> Scenario:
    return dataclasses.replace(scenario, name="", actuation_noise=0.0, perception_noise=0.0)


@dataclass(frozen=True)
class Target:
    """What a restore must fit: the world's part, as the world hands it over."""

    n_sheep: int
    n_dogs: int
    layout: tuple[tuple[str, str, tuple[int, ...], int], ...]
    scenario: Scenario
    params: np.ndarray
    obstacles: Sequence[Obstacle]
    pending: Sequence[Obstacle]
    t: int
    observed: bool
    """The perception of step ``t`` has been drawn."""


def check_fits(snap: WorldSnapshot, target: Target, whole: bool) -> None:
    """A ValueError naming why ``snap`` cannot go into the world described by ``target``
    (into every slot: ``whole``); nothing changed.  The engine states are checked apart
    (:func:`check_engines`, then :func:`engine_mismatch` per slot)."""
    if snap.n_sheep != target.n_sheep or snap.n_dogs != target.n_dogs:
        raise ValueError(
            f"restore: the snapshot has {snap.n_sheep} sheep and {snap.n_dogs} dogs, "
            f"the world {target.n_sheep} and {target.n_dogs}"
        )
    if snap.layout != target.layout:
        raise ValueError("restore: the snapshot's bodies do not match the world's")
    if whole:
        if _without_noise(snap.scenario) != _without_noise(target.scenario):
            raise ValueError("restore: the snapshot was taken of another scenario")
        return
    same_scenario = snap.scenario is target.scenario or snap.scenario == target.scenario
    if not same_scenario or snap.params.tobytes() != target.params.tobytes():
        raise ValueError(
            "restore: into some slots needs the world's scenario and noise levels to be "
            "the snapshot's (restore into every slot to bring them back)"
        )
    if not same_obstacles(snap.obstacles, target.obstacles):
        raise ValueError(
            "restore: into some slots needs the world's obstacles to be the snapshot's "
            f"({len(target.obstacles)} present, the snapshot {len(snap.obstacles)}; "
            "restore into every slot to bring them back)"
        )
    if not same_obstacles(snap.pending, target.pending) or (snap.pending and snap.t != target.t):
        raise ValueError(
            "restore: into some slots needs the same obstacles still to drop, at the same "
            f"step (world step {target.t}, the snapshot's {snap.t})"
        )
    due = bool(target.pending) and target.pending[0].appear_at <= target.t
    if due and not (target.observed and snap.observed):
        raise ValueError(
            f"restore: an obstacle drops at this step ({target.t}) and its perception is not "
            "drawn yet (before or after the drop is the caller's order); restore into every "
            "slot, or once the step is observed or taken"
        )


def _fail(message: str) -> None:
    raise ValueError(f"restore: {message}")


def check_fields(snap: WorldSnapshot) -> None:
    """A ValueError naming the first field of ``snap`` that is not what a world writes
    (a snapshot is plain data a caller can edit, or a file can carry)."""
    count = len(snap.episodes) if isinstance(snap.episodes, tuple) else -1
    if count < 1 or not all(
        isinstance(e, int) and not isinstance(e, bool) and e >= 0 for e in snap.episodes
    ):
        _fail("the snapshot's episodes are not a tuple of slots")
    if not isinstance(snap.seeds, tuple) or len(snap.seeds) != count:
        _fail(f"the snapshot holds {len(snap.seeds)} seeds for {count} episodes")
    for seed in snap.seeds:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            _fail(f"the snapshot's seed {seed!r} is not a whole number >= 0")
    if isinstance(snap.t, bool) or not isinstance(snap.t, int | np.integer) or snap.t < 0:
        _fail(f"the snapshot's step counter {snap.t!r} is not a whole number >= 0")
    if not isinstance(snap.observed, bool | np.bool_):
        _fail("the snapshot's observed flag is not a bool")
    if not isinstance(snap.scenario, Scenario):
        _fail("the snapshot's scenario is not a Scenario")
    for name in ("obstacles", "pending"):
        group = getattr(snap, name)
        if not isinstance(group, tuple) or not all(isinstance(o, Obstacle) for o in group):
            _fail(f"the snapshot's {name} are not a tuple of obstacles")
    from .kernel_params import param_vector

    expected = param_vector(snap.scenario)
    if not (
        isinstance(snap.params, np.ndarray)
        and snap.params.dtype == expected.dtype
        and snap.params.tobytes() == expected.tobytes()
    ):
        _fail("the snapshot's kernel parameters are not its scenario's")
    if not (
        isinstance(snap.packed, np.ndarray)
        and snap.packed.dtype == np.uint8
        and snap.packed.ndim == 2
        and snap.packed.shape[0] == count
    ):
        _fail(f"the snapshot's packed rows are not ({count}, bytes) uint8")
    width = max((offset + _nbytes(dt, shape) for _, dt, shape, offset in snap.layout), default=0)
    if snap.packed.shape[1] < width:
        _fail(f"the snapshot's packed rows hold {snap.packed.shape[1]} bytes, its layout {width}")
    if not isinstance(snap.engines, tuple) or len(snap.engines) != count:
        _fail(f"the snapshot holds {len(snap.engines)} engine states for {count} episodes")


def _nbytes(dtype: str, shape: tuple[int, ...]) -> int:
    return int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize


INTEGER_RANGES: dict[str, tuple[int, int | None]] = {
    "behaviour": (0, 2),
    "last_behaviour": (-1, 2),
    "steps": (0, None),
    "counts": (0, None),
    "switches": (0, None),
    "stalled": (0, None),
    "bound_steps": (0, None),
}
"""The whole-number arrays a snapshot may hold, and their ranges (None: unbounded)."""
NON_NEGATIVE = ("_d_gcm_goal", "_d_far_gcm", "path", "gcm_sum")
"""Float arrays that are distances or sums of distances."""


def check_contents(snap: WorldSnapshot, geometry: ObstacleGeometry) -> None:
    """A ValueError naming the first of the snapshot's arrays whose values a world could
    not hold: booleans other than 0/1, indices or codes out of range, counts below zero or
    beyond the step counter, numbers that are not finite, a body outside the paddock or
    inside one of the snapshot's obstacles (``geometry``: the planner's geometry of its
    obstacles), an episode running past its end."""
    arrays = snap.arrays
    n, sc = snap.n_sheep, snap.scenario
    for name, values in arrays.items():
        where = f"the snapshot's {name}"
        if values.dtype == np.bool_:
            if values.view(np.uint8).max(initial=0) > 1:
                _fail(f"{where} holds a flag that is neither true nor false")
        elif values.dtype.kind == "f":
            if not np.all(np.isfinite(values)):
                _fail(f"{where} holds a number that is not finite")
            if name in NON_NEGATIVE and values.min(initial=0.0) < 0:
                _fail(f"{where} holds a negative distance")
        elif name in INTEGER_RANGES:
            lo, hi = INTEGER_RANGES[name]
            if values.min(initial=lo) < lo or (hi is not None and values.max(initial=hi) > hi):
                _fail(f"{where} holds a value outside [{lo}, {'...' if hi is None else hi}]")
    furthest = arrays["_furthest"]
    if furthest.size and (furthest.min() < 0 or furthest.max() >= n):
        _fail(f"the snapshot's _furthest names a sheep outside 0..{n - 1}")
    steps, active, success = arrays["steps"], arrays["active"], arrays["success"]
    if steps.size and (steps.max() > snap.t or steps.max() > sc.max_steps):
        _fail(
            f"the snapshot's steps reach {int(steps.max())}, beyond its step counter "
            f"({snap.t}) or budget ({sc.max_steps})"
        )
    if np.any(active & (success | (steps >= sc.max_steps))):
        _fail("the snapshot has an episode running past its end (succeeded or out of steps)")
    from .geometry import admissible_points

    model, size = sc.model, sc.paddock_size
    for k, pos in enumerate(arrays["pos"]):
        for body, radius in ((slice(0, n), model.sheep_radius), (slice(n, None), model.dog_radius)):
            ok = admissible_points(pos[body], radius, size, geometry, 1e-6)
            if not ok.all():
                _fail(
                    f"the snapshot's episode {snap.episodes[k]} has a body outside the paddock "
                    "or inside an obstacle"
                )


def check_engines(
    snap: WorldSnapshot, spaces: Sequence[EpisodeSpace], obstacles: Sequence[Obstacle]
) -> None:
    """A ValueError naming the first engine state of ``snap`` that cannot go into the
    ``spaces`` (one per engine state) once they hold ``obstacles``: damaged
    (:func:`._engine.state.problem`), or not the state of the same episode as the
    snapshot's arrays (its bodies elsewhere than the episode's positions)."""
    positions = snap.arrays["pos"]
    for k, (space, engine) in enumerate(zip(spaces, snap.engines, strict=True)):
        why = engine_state.problem(space, obstacles, engine)
        if why:
            _fail(f"the snapshot's episode {snap.episodes[k]}: {why}")
        p = engine.bodies[:, :2].view(np.float64)
        if p.shape != positions[k].shape or p.tobytes() != positions[k].tobytes():
            _fail(
                f"the snapshot's episode {snap.episodes[k]}: its engine state is another "
                "episode's (its bodies are not at the episode's positions)"
            )


def engine_mismatch(space: EpisodeSpace, obstacles: Sequence[Obstacle], engine: EngineState) -> str:
    """Why a (valid) engine state cannot be written into ``space`` ('' if it can)."""
    return engine_state.mismatch(space, obstacles, engine)


def capture_engines(
    spaces: Sequence[EpisodeSpace], obstacles: Sequence[Obstacle]
) -> tuple[EngineState, ...]:
    """Each space's engine state between steps (``obstacles``: the world's, in order)."""
    return tuple(engine_state.capture(space, obstacles) for space in spaces)


def restore_engine(space: EpisodeSpace, obstacles: Sequence[Obstacle], engine: EngineState) -> None:
    """Write an engine state into a space (:func:`check_fits` said it fits)."""
    engine_state.restore(space, obstacles, engine)
