"""The contract between the simulator and its policies.

What the dogs perceive (``Observation``, batched over episodes), what a policy answers
(``Decision``), the behaviour codes, and the ``Policy`` protocol.  ``policies`` needs
nothing else from the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

DRIVE, COLLECT, REST = 0, 1, 2
"""Behaviour codes of a dog (the paper's three actions)."""
BEHAVIOURS = ("drive", "collect", "rest")
"""Behaviour names, indexed by code."""


@dataclass
class Observation:
    """Perceived state of K episodes with M dogs and N sheep (arrays are read-only views).

    ``d_gcm_goal`` and ``d_far_gcm`` are the paper's two state variables (Section III),
    in metres; policies that want the normalised form divide by ``diagonal``.
    """

    perceived: np.ndarray
    """(K, M, N, 2) sheep positions as each dog perceives them (perception noise applied)."""
    gcm: np.ndarray
    """(K, M, 2) perceived global centre of mass of the flock."""
    furthest: np.ndarray
    """(K, M) index of the perceived sheep furthest from the perceived GCM."""
    d_gcm_goal: np.ndarray
    """(K, M) distance GCM -> goal (m)."""
    d_far_gcm: np.ndarray
    """(K, M) distance furthest sheep -> GCM (m)."""
    dogs: np.ndarray
    """(K, M, 2) true dog positions (a dog knows where it is)."""
    goal: np.ndarray
    """(2,) goal position."""
    f_n: float
    """Clustering radius f_N = r_a N^(2/3) (m)."""
    r_a: float
    """Sheep interaction distance (m)."""
    diagonal: float
    """Paddock diagonal, the paper's MaxD (m)."""
    active: np.ndarray
    """(K,) episodes still running; decisions for the others are ignored."""
    step: int
    """Steps taken so far."""

    @property
    def features(self) -> np.ndarray:
        """(K, M, 2) the paper's NN input: both distances over the paddock diagonal."""
        return np.stack([self.d_gcm_goal, self.d_far_gcm], axis=-1) / self.diagonal


@dataclass
class Decision:
    """A policy's answer: one behaviour per dog, which sheep a collecting dog fetches, and
    where round the flock a driving dog stands."""

    behaviour: np.ndarray
    """(K, M) integers: 0 drive, 1 collect, 2 rest."""
    collect_index: np.ndarray | None = None
    """(K, M) sheep to collect; None means the furthest sheep (Strombom)."""
    drive_angle: np.ndarray | None = None
    """(K, M) angle (rad, in [-pi, pi]) by which a driving dog's point is turned round the
    GCM off the line behind the flock (positive: anticlockwise); None means 0, Strombom's
    driving point, for every dog."""

    def checked(
        self, *, n_episodes: int, n_dogs: int, n_sheep: int, active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """The decision as arrays the compiled kernels can index with (int64 codes and
        indices, float64 angles).

        Refused with a ValueError naming the episode and dog when a behaviour code, a
        sheep index or an angle of a running episode is not one (the kernels read them
        unchecked), or when the arrays have the wrong shape or kind.
        """
        shape = (n_episodes, n_dogs)
        behaviour = _integer_array("behaviour", self.behaviour, shape)
        _refuse_outside("behaviour", behaviour, DRIVE, REST, "a behaviour code", active)
        collect_index = None
        if self.collect_index is not None:
            collect_index = _integer_array("collect_index", self.collect_index, shape)
            _refuse_outside("collect_index", collect_index, 0, n_sheep - 1, "a sheep index", active)
        angle = None
        if self.drive_angle is not None:
            angle = _angle_array(self.drive_angle, shape, active)
        return behaviour, collect_index, angle


def _angle_array(values: object, shape: tuple[int, int], active: np.ndarray) -> np.ndarray:
    array = np.asarray(values)
    if array.shape != shape:
        raise ValueError(f"drive_angle: expected shape {shape}, got {array.shape}")
    if array.dtype.kind not in "iuf":
        raise ValueError(f"drive_angle: expected numbers, got dtype {array.dtype}")
    array = np.ascontiguousarray(array, dtype=np.float64)
    bad = ~(np.abs(array) <= np.pi) & np.asarray(active, dtype=bool)[:, None]  # NaN too
    if bad.any():
        k, j = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(
            f"drive_angle: {array[k, j]} for episode {k}, dog {j} is not an angle in [-pi, pi]"
        )
    return np.where(np.isfinite(array), array, 0.0)  # finished episodes' entries are unused


def _integer_array(name: str, values: object, shape: tuple[int, int]) -> np.ndarray:
    if (
        isinstance(values, np.ndarray)
        and values.dtype == np.int64
        and values.shape == shape
        and values.flags.c_contiguous
    ):
        return values  # what the shipped policies hand over: nothing to convert
    array = np.asarray(values)
    if array.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {array.shape}")
    if array.dtype.kind not in "iu":
        raise ValueError(f"{name}: expected integers, got dtype {array.dtype}")
    return np.ascontiguousarray(array, dtype=np.int64)


def _refuse_outside(
    name: str, values: np.ndarray, lo: int, hi: int, what: str, active: np.ndarray
) -> None:
    flat = values.ravel().tolist()  # plain Python is faster than ufuncs on a few values
    if not flat or (lo <= min(flat) and max(flat) <= hi):  # the usual case
        return
    bad = ((values < lo) | (values > hi)) & np.asarray(active, dtype=bool)[:, None]
    if bad.any():
        k, j = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(
            f"{name}: {values[k, j]} for episode {k}, dog {j} is not {what} in [{lo}, {hi}]"
        )


class Policy(Protocol):
    """A dog policy: the batched observation in, a behaviour per episode and dog out.

    A policy that needs the simulator's true state as well (an oracle, such as
    ``lookahead``; no deployable dog has it) may also have a method ``bind(world)``:
    whatever steps a world under a policy (``shepherd2d.runner.bind_policy``) calls it
    with that world before the first step, and again for each new world.  The protocol
    does not require it; policies without one are called exactly as before.
    """

    name: str

    def __call__(self, obs: Observation) -> Decision: ...
