"""A world's per-episode state, packed: each episode's row of many small arrays copied
into one byte row and back in one compiled call (:func:`gather_rows`, :func:`scatter_rows`),
for snapshots."""

from __future__ import annotations

import numpy as np

from .compiled import jit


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
