"""A plain-numpy implementation of the Strombom sheep rule, written independently of
the compiled kernel: the tests check the kernel against it, and the benchmark
compares their speed side by side.

Deterministic part only: angular noise and grazing moves are left out, so it
matches the kernel when ``e = 0`` and ``p_graze = 0`` (and no actuation noise).
"""

from __future__ import annotations

import numpy as np

from .params import ModelParams


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, norm, out=np.zeros_like(v), where=norm > 0)


def sheep_displacement(
    sheep: np.ndarray, dogs: np.ndarray, heading: np.ndarray, model: ModelParams
) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (N, 2) and new unit heading (N, 2) of every sheep for one step."""
    n = len(sheep)
    diff = sheep[:, None, :] - sheep[None, :, :]  # i minus o
    dist = np.linalg.norm(diff, axis=-1)
    close = (dist < model.r_a) & (dist > 0)
    away = np.divide(diff, dist[..., None], out=np.zeros_like(diff), where=dist[..., None] > 0)
    repulse = _unit((away * close[..., None]).sum(axis=1))
    k = n - 1 if model.n_neighbours <= 0 else min(model.n_neighbours, n - 1)
    masked = dist + np.diag(np.full(n, np.inf))
    nearest = np.argsort(masked, axis=1, kind="stable")[:, :k]
    centre = sheep[nearest].mean(axis=1) if k > 0 else sheep
    attract = _unit(centre - sheep)
    to_dogs = sheep[:, None, :] - dogs[None, :, :]
    dog_dist = np.linalg.norm(to_dogs, axis=-1)
    near = dog_dist < model.r_s
    dog_away = np.divide(
        to_dogs, dog_dist[..., None], out=np.zeros_like(to_dogs), where=dog_dist[..., None] > 0
    )
    flee = _unit((dog_away * near[..., None]).sum(axis=1))
    influenced = near.any(axis=1)
    h = _unit(model.h * heading + model.c * attract + model.rho_a * repulse + model.rho_s * flee)
    graze = _unit(model.rho_a * repulse) if model.graze_repulsion else np.zeros_like(sheep)
    move = np.where(influenced[:, None], h, graze) * model.delta
    new_heading = np.where(np.linalg.norm(move, axis=1, keepdims=True) > 0, _unit(move), heading)
    return move, new_heading
