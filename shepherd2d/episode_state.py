"""A world's per-episode state, declared once: every array whose first axis is the episode,
with its row's shape, dtype, starting value and what a snapshot does with it
(:data:`EPISODE_STATE`); and the packing a snapshot copies the captured ones with, each
episode's row of all of them in one byte row, in one compiled call each way
(:class:`Packing`, :func:`gather_rows`, :func:`scatter_rows`).

:class:`~shepherd2d.world.World` allocates its arrays from the declaration and the snapshot
takes exactly the ones it tags ``captured``; a test checks that every per-episode array a
world holds is declared here.
"""

from __future__ import annotations

import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .compiled import jit

Kind = Literal["captured", "scratch", "local"]


@dataclass(frozen=True)
class EpisodeArray:
    """One per-episode array of a world: ``(K, *row)``."""

    name: str
    """The world's attribute."""
    row: tuple[str | int, ...]
    """One episode's row: sizes, or names of the world's dimensions (:func:`dimensions`)."""
    dtype: str
    fill: float = 0
    """Its value in a new world (before the world writes its start into it)."""
    kind: Kind = "captured"
    """``captured``: it decides the episode's future, so a snapshot copies it;
    ``scratch``: every step rewrites it before reading it (nothing to copy); ``local``: it
    describes the world's own objects (addresses of its spaces), not the episode."""
    doc: str = ""

    def shape(self, k: int, dims: Mapping[str, int]) -> tuple[int, ...]:
        return (k, *(dims[d] if isinstance(d, str) else d for d in self.row))

    def allocate(self, k: int, dims: Mapping[str, int]) -> np.ndarray:
        return np.full(self.shape(k, dims), self.fill, dtype=self.dtype)


EPISODE_STATE: tuple[EpisodeArray, ...] = (
    EpisodeArray("pos", ("bodies", 2), "f8", doc="positions: sheep, then dogs"),
    EpisodeArray("heading", ("sheep", 2), "f8", doc="the sheep's unit headings"),
    EpisodeArray("rng", (), "u8", doc="the episode's random stream (SplitMix64 state)"),
    EpisodeArray("active", (), "?", fill=True, doc="still running"),
    EpisodeArray("behaviour", ("dogs",), "i8", doc="each dog's behaviour this step"),
    EpisodeArray("target", ("dogs", 2), "f8", doc="each dog's target"),
    EpisodeArray("waypoint", ("dogs", 2), "f8", doc="where each dog heads for its target"),
    EpisodeArray("_perceived", ("dogs", "sheep", 2), "f8", doc="each dog's noisy view"),
    EpisodeArray("_gcm", ("dogs", 2), "f8", doc="the perceived GCM"),
    EpisodeArray("_furthest", ("dogs",), "i8", doc="the perceived furthest sheep"),
    EpisodeArray("_d_gcm_goal", ("dogs",), "f8", doc="perceived distance GCM -> goal"),
    EpisodeArray("_d_far_gcm", ("dogs",), "f8", doc="perceived distance furthest -> GCM"),
    EpisodeArray("success", (), "?", doc="every sheep reached the goal"),
    EpisodeArray("steps", (), "i8", doc="steps taken"),
    EpisodeArray("counts", ("dogs", 3), "i8", doc="steps of each behaviour per dog"),
    EpisodeArray("switches", ("dogs",), "i8", doc="behaviour switches per dog"),
    EpisodeArray("path", ("dogs",), "f8", doc="distance each dog walked"),
    EpisodeArray("gcm_sum", (), "f8", doc="sum over steps of the true GCM-goal distance"),
    EpisodeArray("stalled", (), "i8", doc="steps on which nothing moved"),
    EpisodeArray("last_behaviour", ("dogs",), "i8", fill=-1, doc="the previous behaviour"),
    EpisodeArray("bound_steps", (), "i8", doc="the kinematic bound of the episode's start"),
    EpisodeArray(
        "_disp", ("records", 2), "f8", doc="desired displacements, one row per body record"
    ),
    EpisodeArray("_no_turn", ("dogs",), "f8", kind="scratch", doc="the default drive angle"),
    EpisodeArray("_substeps", (), "i8", kind="scratch", doc="this step's sub-steps"),
    EpisodeArray("_trial", (), "?", kind="scratch", doc="this step needs a contact trial"),
    EpisodeArray("_moved", ("bodies",), "?", kind="scratch", doc="put back by the hard walls"),
    EpisodeArray("_io_table", ("io",), "i8", kind="local", doc="addresses of the episode's space"),
)
"""Every per-episode array of a :class:`~shepherd2d.world.World`, in the order a snapshot
packs the captured ones."""


def captured() -> tuple[str, ...]:
    """The names a snapshot copies, in packing order."""
    return tuple(a.name for a in EPISODE_STATE if a.kind == "captured")


def dimensions(n_sheep: int, n_dogs: int, records: int, io_columns: int) -> dict[str, int]:
    """The named sizes the rows of :data:`EPISODE_STATE` are given in."""
    return {
        "sheep": n_sheep,
        "dogs": n_dogs,
        "bodies": n_sheep + n_dogs,
        "records": records,
        "io": io_columns,
    }


def allocate(owner: object, k: int, dims: Mapping[str, int], *, using: str | None = None) -> None:
    """Set ``owner``'s arrays of :data:`EPISODE_STATE` whose row sizes ``dims`` all knows
    (and, with ``using``, whose row names that dimension): a world allocates in two goes,
    since its spaces' record count is known only once they are built."""
    for spec in EPISODE_STATE:
        named = {d for d in spec.row if isinstance(d, str)}
        if named <= set(dims) and (using is None or using in named):
            setattr(owner, spec.name, spec.allocate(k, dims))


@dataclass(frozen=True, eq=False)
class Packing:
    """Arrays (one row per episode) as byte views of one packed row per episode, for
    :func:`gather_rows` and :func:`scatter_rows`."""

    arrays: tuple[np.ndarray, ...]
    """The arrays it was made for (a rebound attribute needs a new packing)."""
    views: tuple[np.ndarray, ...]
    offsets: np.ndarray
    """Byte offset of each view in a packed row (:func:`row_offsets`)."""
    layout: tuple[tuple[str, str, tuple[int, ...], int], ...]
    """Per array: name, dtype, the shape of one episode's row, its byte offset."""
    width: int

    @classmethod
    def of(cls, names: Sequence[str], arrays: Sequence[np.ndarray], k: int) -> Packing:
        """The packing of ``arrays`` (called ``names``), each (K, ...) and C-contiguous;
        a ValueError naming the first that is not."""
        views = []
        for name, array in zip(names, arrays, strict=True):
            if not (isinstance(array, np.ndarray) and array.shape[:1] == (k,)):
                raise ValueError(f"snapshot: world.{name} is not an array with one row per episode")
            if not array.flags.c_contiguous:
                raise ValueError(f"snapshot: world.{name} is not C-contiguous")
            views.append(array.reshape(k, -1).view(np.uint8))
        offsets, width = row_offsets([v.shape[1] for v in views])
        layout = tuple(
            (name, a.dtype.str, tuple(a.shape[1:]), int(at))
            for name, a, at in zip(names, arrays, offsets, strict=True)
        )
        return cls(tuple(arrays), tuple(views), offsets, layout, width)

    def holds(self, arrays: Sequence[np.ndarray]) -> bool:
        """Whether it was made for these very array objects."""
        return len(arrays) == len(self.arrays) and all(map(operator.is_, self.arrays, arrays))

    def gather(self, rows: Sequence[int]) -> np.ndarray:
        """``(len(rows), width)`` uint8: each row's bytes of every array."""
        out = np.empty((len(rows), self.width), dtype=np.uint8)
        gather_rows(self.views, self.offsets, np.array(rows, dtype=np.int64), out)
        return out

    def scatter(self, rows: Sequence[int], packed: np.ndarray, pick: Sequence[int]) -> None:
        """``packed[pick[r]]`` back into row ``rows[r]`` of every array."""
        scatter_rows(
            self.views,
            self.offsets,
            np.array(rows, dtype=np.int64),
            packed,
            np.array(pick, dtype=np.int64),
        )


@jit()
def gather_rows(
    views: tuple[np.ndarray, ...], offsets: np.ndarray, rows: np.ndarray, out: np.ndarray
) -> None:
    """Row ``rows[r]`` of every byte view (``(K, n_i)`` uint8) into ``out[r]``, view ``i``
    at ``offsets[i]`` (:func:`row_offsets`): many small arrays' rows copied in one call
    instead of one NumPy call each."""
    for r in range(rows.shape[0]):
        for i, view in enumerate(views):
            out[r, offsets[i] : offsets[i] + view.shape[1]] = view[rows[r]]


@jit()
def scatter_rows(
    views: tuple[np.ndarray, ...],
    offsets: np.ndarray,
    rows: np.ndarray,
    packed: np.ndarray,
    pick: np.ndarray,
) -> None:
    """The inverse of :func:`gather_rows`: ``packed[pick[r]]`` back into row ``rows[r]`` of
    every byte view."""
    for r in range(rows.shape[0]):
        for i, view in enumerate(views):
            view[rows[r]] = packed[pick[r], offsets[i] : offsets[i] + view.shape[1]]


def row_offsets(widths: list[int]) -> tuple[np.ndarray, int]:
    """Where each of the byte views of ``widths`` bytes a row starts in a packed row, each
    on an 8-byte boundary (so that every array read back from it is aligned), and the
    packed row's width."""
    offsets, at = [], 0
    for n in widths:
        offsets.append(at)
        at += (n + 7) // 8 * 8
    return np.array(offsets, dtype=np.int64), at
