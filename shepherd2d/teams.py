"""Several dogs as a team: who fetches which sheep, and where each driving dog stands.

Independent Strombom (``strombom`` with M dogs) lets every dog run the one-dog rule on
its own view, so all of them fetch the same straggler and drive from the same point: the
baseline.  ``coordinated`` splits the flock between the dogs and spreads the drivers:

- **Shares.** On the team's view of the flock (the mean of the dogs' perceived positions
  and GCMs), every sheep belongs to the dog nearest to it.  A dog left without a sheep (two
  dogs side by side) takes, from the largest share, the sheep nearest to itself, until
  every dog has one (when N >= M).  Shares are disjoint, so no two dogs fetch one sheep.
- **Behaviour.** Each dog applies Strombom's switch to its own share: it collects its
  share's sheep furthest from the GCM while that one lies beyond f_N, else it drives.
- **Driving arc.** The driving dogs stand on the circle of Strombom's driving distance
  ``d = drive_offset_factor * r_a * sqrt(N)`` round the GCM, evenly spread over the arc
  whose chord is the flock's diameter when packed at spacing r_a, ``2 R`` with
  ``R = r_a * sqrt(N / pi)``: half-angle ``asin(min(1, R / d))`` (34 degrees with the
  default factor), so the arc widens as sqrt(N).  They keep their left-to-right order
  round the flock, so no two cross.

With one dog every rule reduces to Strombom's (its share is the whole flock, its arc a
point): ``coordinated`` with M = 1 takes the very decisions of ``strombom``.
"""

from __future__ import annotations

import math

import numpy as np

from .observation import DRIVE, Decision, Observation


def team_gcm(obs: Observation) -> np.ndarray:
    """(K, 2) the team's GCM: the mean of the dogs' own (with one dog, its own)."""
    return obs.gcm[:, 0] if obs.gcm.shape[1] == 1 else obs.gcm.mean(axis=1)


def team_view(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    """The team's picture of the flock: (K, N, 2) sheep and (K, 2) GCM, the means of the
    dogs' own views (with one dog, its view itself)."""
    sheep = obs.perceived[:, 0] if obs.perceived.shape[1] == 1 else obs.perceived.mean(axis=1)
    return sheep, team_gcm(obs)


def shares(sheep: np.ndarray, dogs: np.ndarray) -> np.ndarray:
    """(K, N) owner dog of every sheep: the nearest dog, then each dog without a sheep
    takes the largest share's sheep nearest to itself (lowest index on ties)."""
    n = sheep.shape[1]
    m = dogs.shape[1]
    d2 = ((sheep[:, None, :, :] - dogs[:, :, None, :]) ** 2).sum(axis=-1)  # (K, M, N)
    owner = d2.argmin(axis=1)
    if m == 1 or n < m:
        return owner
    sizes = np.stack([(owner == j).sum(axis=1) for j in range(m)], axis=1)  # (K, M)
    for k in np.flatnonzero((sizes == 0).any(axis=1)):
        for j in range(m):
            if sizes[k, j] > 0:
                continue
            donor = int(np.argmax(sizes[k]))  # it has >= 2 sheep while some dog has none
            mine = np.flatnonzero(owner[k] == donor)
            take = int(mine[np.argmin(d2[k, j, mine])])
            owner[k, take] = j
            sizes[k, donor] -= 1
            sizes[k, j] += 1
    return owner


def own_straggler(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    """(K, M) each dog's share's sheep furthest from the team GCM, and its distance (m).
    One dog: the observation's own furthest sheep and distance, unchanged."""
    if obs.perceived.shape[1] == 1:
        return obs.furthest, obs.d_far_gcm
    sheep, gcm = team_view(obs)
    owner = shares(sheep, obs.dogs)
    dist = np.linalg.norm(sheep - gcm[:, None, :], axis=-1)  # (K, N)
    m = obs.dogs.shape[1]
    mine = owner[:, None, :] == np.arange(m)[None, :, None]  # (K, M, N)
    score = np.where(mine, dist[:, None, :], -1.0)
    index = score.argmax(axis=-1)
    far = np.take_along_axis(score, index[..., None], axis=-1)[..., 0]
    return index, np.maximum(far, 0.0)


def own_inputs(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    """(K, M) each dog's straggler and (K, M, 2) its view as the shared network and the
    PettingZoo agents take it: distance GCM -> goal and its straggler's distance to the
    GCM, over the paddock diagonal (one dog: ``obs.furthest`` and ``obs.features``)."""
    straggler, far = own_straggler(obs)
    return straggler, np.stack([obs.d_gcm_goal, far], axis=-1) / obs.diagonal


def arc_half_angle(n_sheep: int, r_a: float, drive_offset_factor: float = 1.0) -> float:
    """Half-angle (rad) of the drivers' arc: its chord is the packed flock's diameter."""
    radius = r_a * math.sqrt(n_sheep / math.pi)
    reach = drive_offset_factor * r_a * math.sqrt(n_sheep)
    return math.asin(min(1.0, radius / reach))


def drive_angles(obs: Observation, driving: np.ndarray, half_angle: float) -> np.ndarray:
    """(K, M) each driving dog's angle off the line behind the flock: evenly over
    [-half_angle, half_angle], in the order the dogs stand round the GCM."""
    gcm = team_gcm(obs)
    behind = gcm - obs.goal[None, :]
    base = np.arctan2(behind[:, 1], behind[:, 0])  # (K,)
    rel = obs.dogs - gcm[:, None, :]
    where = np.arctan2(rel[..., 1], rel[..., 0]) - base[:, None]
    where = (where + np.pi) % (2 * np.pi) - np.pi  # (K, M) each dog's angle off that line
    angles = np.zeros(driving.shape)
    for k in np.flatnonzero(driving.sum(axis=1) >= 2):
        dogs = np.flatnonzero(driving[k])
        order = dogs[np.argsort(where[k, dogs], kind="stable")]
        slots = np.linspace(-half_angle, half_angle, len(order))
        angles[k, order] = slots
    return angles


def team_decision(
    obs: Observation,
    behaviour: np.ndarray,
    *,
    straggler: np.ndarray | None = None,
    drive_offset_factor: float = 1.0,
) -> Decision:
    """The decision that sends each dog where ``behaviour`` (K, M) says under the team's
    rules: a collecting dog fetches its own share's straggler (``straggler``: the index
    :func:`own_straggler` already gave for ``obs``, else it is computed), the driving dogs
    spread on the arc.  One dog: Strombom's targets (the furthest sheep, the point behind
    the GCM)."""
    if obs.dogs.shape[1] == 1:
        return Decision(behaviour=behaviour, collect_index=obs.furthest)
    index = own_straggler(obs)[0] if straggler is None else straggler
    half = arc_half_angle(obs.perceived.shape[2], obs.r_a, drive_offset_factor)
    angles = drive_angles(obs, behaviour == DRIVE, half)
    return Decision(behaviour=behaviour, collect_index=index, drive_angle=angles)
