"""The contract between the simulator and its policies.

What the dogs perceive (``Observation``, batched over episodes), what a policy answers
(``Decision``), the behaviour codes, the ``Policy`` protocol, the features the envs
observe, and how the envs' Box actions become decisions.  ``policies`` needs
nothing else from the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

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
    waypoint: np.ndarray | None = None
    """(K, M, 2) where the flock heads for from the perceived GCM: the goal in open ground
    (and where the straight way is clear), else the next way-point of its route round the
    obstacles (:func:`shepherd2d.route.route_waypoint`); None means the goal."""
    size: float = 0.0
    """The paddock's side L (m); 0 where the observation was built by hand without it."""

    @property
    def features(self) -> np.ndarray:
        """(K, M, 2) the paper's NN input: both distances over the paddock diagonal."""
        return np.stack([self.d_gcm_goal, self.d_far_gcm], axis=-1) / self.diagonal


@dataclass
class Decision:
    """A policy's answer: one behaviour per dog, which sheep a collecting dog fetches, and
    where round the flock a driving dog stands -- or, for direct control, the velocity
    each dog walks at this step."""

    behaviour: np.ndarray
    """(K, M) integers: 0 drive, 1 collect, 2 rest."""
    collect_index: np.ndarray | None = None
    """(K, M) sheep to collect; None means the furthest sheep (Strombom)."""
    drive_angle: np.ndarray | None = None
    """(K, M) angle (rad, in [-pi, pi]) by which a driving dog's point is turned round the
    GCM off the line behind the flock (positive: anticlockwise); None means 0, Strombom's
    driving point, for every dog."""
    velocity: np.ndarray | None = None
    """(K, M, 2) direct control: each dog's velocity this step as a fraction of its top
    speed ``delta_s`` (a vector of length at most 1); the dog is then moved by the physics
    alone (walls, obstacles and sheep in its way are solid), with no target, planner,
    stop rule or heading noise, and its ``behaviour`` is only what the step is counted
    as.  None: every dog follows its behaviour."""

    def checked(
        self, *, n_episodes: int, n_dogs: int, n_sheep: int, active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """The decision as arrays the compiled kernels can index with (int64 codes and
        indices, float64 angles).

        Refused with a ValueError naming the episode and dog when a behaviour code, a
        sheep index, an angle or a velocity of a running episode is not one (the kernels
        read them unchecked), or when the arrays have the wrong shape or kind.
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

    def checked_velocity(self, *, n_episodes: int, n_dogs: int, active: np.ndarray) -> np.ndarray:
        """``velocity`` as a (K, M, 2) float64 array, or a ValueError naming the episode and
        dog whose velocity is not finite or longer than 1 (a fraction of top speed)."""
        array = np.asarray(self.velocity)
        shape = (n_episodes, n_dogs, 2)
        if array.shape != shape:
            raise ValueError(f"velocity: expected shape {shape}, got {array.shape}")
        if array.dtype.kind not in "iuf":
            raise ValueError(f"velocity: expected numbers, got dtype {array.dtype}")
        array = np.ascontiguousarray(array, dtype=np.float64)
        length = np.sqrt(array[..., 0] ** 2 + array[..., 1] ** 2)
        bad = ~(length <= 1.0 + 1e-9) & np.asarray(active, dtype=bool)[:, None]  # NaN too
        if bad.any():
            k, j = (int(v) for v in np.argwhere(bad)[0])
            raise ValueError(
                f"velocity: {array[k, j].tolist()} for episode {k}, dog {j} is not a "
                "velocity of length at most 1 (a fraction of the dog's top speed)"
            )
        return np.where(np.isfinite(array), array, 0.0)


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


class TrueWorld(Protocol):
    """What a policy handed the world by ``bind(world)`` (an oracle: it reads the true
    state) may use of it: :class:`shepherd2d.world.World` is one.  Declared here, with the
    contracts, so that an oracle in ``policies`` depends on this interface and not on the
    world's module (``tests/test_layers.py`` keeps ``policies`` to the contracts).
    """

    n_episodes: int
    n_dogs: int
    seeds: list[int]
    scenario: Any
    t: int
    obstacles: list[Any]
    success: np.ndarray
    steps: np.ndarray

    @property
    def last_observation(self) -> Observation | None: ...

    @property
    def sheep(self) -> np.ndarray: ...

    @property
    def done(self) -> bool: ...

    @property
    def restores(self) -> int:
        """How many times the world was restored from a snapshot (a plan made before one
        is stale)."""
        ...

    def observe(self) -> Observation: ...

    def step(self, decision: Decision | np.ndarray) -> None: ...

    def snapshot(self, episodes: Any = None) -> Any: ...

    def restore(self, snapshot: Any, into: Any = None) -> None: ...

    def route_goal(self, x: float, y: float) -> float: ...

    def blank(self, n_episodes: int) -> TrueWorld:
        """A new world of the same scenario with ``n_episodes`` slots, to restore into."""
        ...


RICH_FEATURES = (
    "d_gcm_goal / diagonal",
    "d_far_gcm / diagonal",
    "min(d_far_gcm / (4 f_N), 1)",
    "|dog - gcm| / diagonal",
    "(1 + cos(dog - gcm, gcm - goal)) / 2",
    "(1 + cos(dog - far, far - gcm)) / 2",
    "|dog - far| / diagonal",
    "fraction of sheep beyond f_N of the gcm",
)
"""What each column of :func:`rich_features` is, every one in [0, 1]: the paper's two
inputs, then the straggler in units of Strombom's switch (0.25 is ``d_far_gcm = f_N``),
where the dog is -- how far from the flock, whether behind it on the line from the goal
(1: straight behind, 0.5: beside, 0: between flock and goal), whether behind the furthest
sheep as seen from the flock, how far from that sheep -- and how spread the flock is.
All are perceived (perception noise applied) but the dog's own position, which it knows."""


FLOCK_SHEEP = 5
"""How many of the sheep furthest from the GCM the ``flock`` observation shows."""


def flock_feature_names(n_dogs: int = 1, k: int = FLOCK_SHEEP) -> tuple[str, ...]:
    """What each column of :func:`flock_features` is (``n_dogs`` dogs, ``k`` sheep).

    Vectors are in the flock's frame: origin the perceived GCM, x towards where the flock
    heads for (the goal, or the route's way-point round obstacles), y to its left; those
    to the dogs and the goal over the paddock diagonal; a sheep's offset v (length r) as
    v / (4 f_N + r), which keeps its direction, reads 0.2 at Strombom's switch f_N and
    0.5 at 4 f_N, and never reaches 1; every column lies in [-1, 1]."""
    names = [
        "|waypoint - gcm| / diagonal",
        "dog x / diagonal",
        "dog y / diagonal",
        "gcm x / L",
        "gcm y / L",
        "heading x (the frame's x axis in the paddock)",
        "heading y",
        "d_far_gcm / (4 f_N + d_far_gcm)",
        "fraction of sheep beyond f_N of the gcm",
    ]
    for i in range(k):
        names += [f"sheep {i + 1} x / (4 f_N + r)", f"sheep {i + 1} y / (4 f_N + r)"]
    for j in range(1, n_dogs):
        names += [f"other dog {j} x / diagonal", f"other dog {j} y / diagonal"]
    return tuple(names)


def furthest_sheep(
    obs: Observation, k: int = FLOCK_SHEEP
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``k`` sheep furthest from each dog's perceived GCM, as :func:`flock_features`
    shows them and the envs' parametric action's collect choice picks among them.

    Returns (K, M, k) sheep indices, furthest first (``np.argsort(-r, kind="stable")``:
    the lower index first on ties; the nearest repeated when the flock has fewer than
    ``k``), and what they were ranked by: (K, M, N, 2) the perceived sheep's offsets from
    the perceived GCM and (K, M, N) their lengths ``r``."""
    n = obs.perceived.shape[2]
    rel = obs.perceived - obs.gcm[:, :, None, :]
    r = np.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2)
    order = np.argsort(-r, axis=-1, kind="stable")[..., : min(k, n)]
    if n < k:
        order = np.concatenate([order, np.repeat(order[..., -1:], k - n, axis=-1)], axis=-1)
    return order, rel, r


def flock_features(obs: Observation, k: int = FLOCK_SHEEP) -> np.ndarray:
    """(K, M, F) each dog's view of the flock (:func:`flock_feature_names`): where it
    heads, where the dog stands, where the flock is in the paddock, how spread it is, the
    ``k`` sheep furthest from the GCM (furthest first; the nearest repeated when the flock
    has fewer), the other dogs.  All perceived (perception noise applied) but the dogs'
    own positions; computed from the :class:`Observation` alone, elementwise per episode,
    so an env and a policy run by ``episode`` see the same numbers."""
    kk, m, n = obs.perceived.shape[:3]
    diag, scale = obs.diagonal, 4.0 * obs.f_n
    size = obs.size if obs.size > 0 else obs.diagonal / np.sqrt(2.0)
    gcm = obs.gcm
    target = obs.goal[None, None, :] if obs.waypoint is None else obs.waypoint
    ahead = target - gcm
    dist = np.sqrt(ahead[..., 0] ** 2 + ahead[..., 1] ** 2)
    safe = np.where(dist > 0, dist, 1.0)
    ux = np.where(dist > 0, ahead[..., 0] / safe, 1.0)
    uy = np.where(dist > 0, ahead[..., 1] / safe, 0.0)

    def frame(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(along, left) components of vectors ``v`` (..., 2) in each dog's frame."""
        shape = (slice(None), slice(None)) + (None,) * (v.ndim - 3)
        x, y = ux[shape], uy[shape]
        return v[..., 0] * x + v[..., 1] * y, -v[..., 0] * y + v[..., 1] * x

    dog_x, dog_y = frame(obs.dogs - gcm)
    order, rel, r = furthest_sheep(obs, k)
    far = np.take_along_axis(rel, order[..., None], axis=2)
    far_r = np.take_along_axis(r, order, axis=2)
    far_x, far_y = frame(far)
    columns = [
        dist / diag,
        dog_x / diag,
        dog_y / diag,
        gcm[..., 0] / size,
        gcm[..., 1] / size,
        ux,
        uy,
        obs.d_far_gcm / (scale + obs.d_far_gcm),
        (r > obs.f_n).sum(axis=-1) / n,
    ]
    squash = scale + far_r
    sheep = np.stack([far_x / squash, far_y / squash], axis=-1).reshape(kk, m, 2 * k)
    parts = [np.stack(columns, axis=-1), sheep]
    if m > 1:
        others = np.zeros((kk, m, 2 * (m - 1)))
        for j in range(m):
            v = obs.dogs[:, [i for i in range(m) if i != j]] - gcm[:, j : j + 1]
            x, y = ux[:, j : j + 1], uy[:, j : j + 1]
            along, left = v[..., 0] * x + v[..., 1] * y, -v[..., 0] * y + v[..., 1] * x
            others[:, j] = np.stack([along, left], axis=-1).reshape(kk, -1) / diag
        parts.append(others)
    out = np.concatenate(parts, axis=-1)
    return np.clip(out, -1.0, 1.0)


def _cos_half(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(1 + cos(u, v)) / 2`` over the last axis; 0.5 (no direction) where either is 0."""
    nu = np.sqrt(u[..., 0] * u[..., 0] + u[..., 1] * u[..., 1])
    nv = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])
    dot = u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]
    denom = nu * nv
    cos = np.divide(dot, denom, out=np.zeros_like(dot), where=denom > 0)
    return (1.0 + np.clip(cos, -1.0, 1.0)) / 2.0


def rich_features(obs: Observation) -> np.ndarray:
    """(K, M, 8) the :data:`RICH_FEATURES` of every dog, each in [0, 1] (distances over
    the diagonal clipped at 1).

    Computed from the :class:`Observation` alone, elementwise (no reductions whose order
    depends on the batch but the per-episode sum over sheep), so an environment built with
    ``observation="rich"`` and a policy run by ``episode`` see the same numbers."""
    diag = obs.diagonal
    k, m, n = obs.perceived.shape[:3]
    far = np.take_along_axis(obs.perceived, obs.furthest[:, :, None, None], axis=2)[:, :, 0]
    goal = obs.goal[None, None, :]
    dog_gcm = obs.dogs - obs.gcm
    dog_far = obs.dogs - far
    rel = obs.perceived - obs.gcm[:, :, None, :]
    spread = np.sqrt(rel[..., 0] * rel[..., 0] + rel[..., 1] * rel[..., 1]) > obs.f_n
    columns = (
        obs.d_gcm_goal / diag,
        obs.d_far_gcm / diag,
        obs.d_far_gcm / (4.0 * obs.f_n),
        np.hypot(dog_gcm[..., 0], dog_gcm[..., 1]) / diag,
        _cos_half(dog_gcm, obs.gcm - goal),
        _cos_half(dog_far, far - obs.gcm),
        np.hypot(dog_far[..., 0], dog_far[..., 1]) / diag,
        spread.sum(axis=-1) / n,
    )
    out = np.stack(columns, axis=-1)
    assert out.shape == (k, m, len(RICH_FEATURES))
    return np.clip(out, 0.0, 1.0)


# ---------------------------------------------------------------------- Box actions -> decisions
# The envs' ``action="parametric"`` and ``action="velocity"`` encodings as the world's
# decision: here, with the contracts, so that the envs and a policy that answers in the same
# encoding (``policies.actor``, a PPO actor trained on them) share one mapping.


def collect_rank(choice: np.ndarray) -> np.ndarray:
    """The rank among the :data:`FLOCK_SHEEP` sheep furthest from the GCM (0: the
    furthest) that a parametric action's collect choice ``x`` in [-1, 1] names:
    ``min(k - 1, floor((x + 1) / 2 * k))``, k = FLOCK_SHEEP (-1 the furthest, 1 the k-th,
    k equal slices between)."""
    k = FLOCK_SHEEP
    return np.minimum(k - 1, np.floor((choice + 1.0) / 2.0 * k)).astype(np.int64)


def parametric_behaviour(actions: np.ndarray) -> np.ndarray:
    """(K, M) behaviour codes of (K, M, 5) parametric actions: the argmax of the three
    scores (ties to the lower code: drive before collect before rest)."""
    return np.argmax(actions[..., :3], axis=-1).astype(np.int64)


def parametric_decision(actions: np.ndarray, seen: Observation) -> Decision:
    """(K, M, 5) parametric actions (``shepherd2d.envs.core.PARAMETRIC_ENTRIES``, each
    entry in [-1, 1]) as the world's
    decision: the behaviour :func:`parametric_behaviour`; ``drive_angle = a * pi / 2``
    (the driving point turned by up to a quarter turn round the GCM, positive
    anticlockwise: :attr:`Decision.drive_angle`); ``collect_index`` the sheep of rank
    :func:`collect_rank` in each dog's perceived order of the sheep furthest from its
    perceived GCM (:func:`furthest_sheep`, the order the flock observation shows them
    in)."""
    order = furthest_sheep(seen)[0]
    rank = collect_rank(actions[..., 4])
    index = np.take_along_axis(order, rank[..., None], axis=-1)[..., 0]
    return Decision(
        behaviour=parametric_behaviour(actions),
        collect_index=np.ascontiguousarray(index, dtype=np.int64),
        drive_angle=actions[..., 3] * np.pi / 2,
    )


def velocity_behaviour(actions: np.ndarray) -> np.ndarray:
    """(K, M) what (K, M, 2) velocity actions are counted as: drive when the dog is told
    to move, rest for exactly (0, 0)."""
    still = (actions[..., 0] == 0.0) & (actions[..., 1] == 0.0)
    return np.where(still, REST, DRIVE).astype(np.int64)


def velocity_decision(actions: np.ndarray) -> Decision:
    """(K, M, 2) velocity actions (checked: each entry in [-1, 1]) as the world's
    decision: :attr:`Decision.velocity`, a vector of the square longer than 1 scaled to
    length 1 (the disc is the dog's reach: its top speed), counted as
    :func:`velocity_behaviour`."""
    x, y = actions[..., 0], actions[..., 1]
    length = np.sqrt(x * x + y * y)
    velocity = actions / np.where(length > 1.0, length, 1.0)[..., None]
    return Decision(behaviour=velocity_behaviour(actions), velocity=velocity)
