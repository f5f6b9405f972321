"""The neuro-evolved dog policy's network: an MLP 2 -> 12 -> 6 -> 3 giving Q-values (Section III).

Input: the paper's two state variables, ``Observation.features`` -- distance GCM -> goal
and distance furthest sheep -> GCM, both over the paddock diagonal.  Output: one
Q-value per behaviour (drive, collect, rest); every step each dog takes the argmax
(Eq. 13; a tie goes to the lower index) and collects the furthest sheep.  With several
dogs each feeds the shared network its own view (:meth:`NeuralPolicy._evaluate`).

Activation: **softsign**, ``s(x) = x / (1 + |x|)``, on both hidden layers (the output layer is
linear, as Q-values are).  The paper does not name its activation.  Softsign has the shape
that matters here -- odd, bounded in (-1, 1), slope 1 at 0, saturating -- like tanh, so a
mutation that scales up a weight changes a decision boundary gradually instead of killing
a unit (ReLU units die for good when a mutation pushes them negative on the whole input
range, which matters with only 18 hidden units and no gradient to revive them).  The
deciding reason is reproducibility: softsign is built only from IEEE-754 operations
that are correctly rounded (abs, add, divide), so numpy, torch, SIMD and scalar code
paths all give bit-identical results, whereas library ``tanh`` implementations may
differ by an ulp between a vectorised loop body and its scalar tail, which would make an
episode's decisions depend on how many other episodes share its batch.

Batched, reproducible inference: :class:`NeuralPolicy` evaluates a batch of K episodes,
each with its own weight vector (a ``(P, 135)`` parameter matrix and an episode ->
individual index), in one pass per step.  Matrix products through BLAS may change their
summation order with the batch size, so the layers are written as explicit
multiply-adds over the tiny layer widths in float64, vectorised over episodes and dogs:
``h_j = (((b_j + w_j0 x_0) + w_j1 x_1) + ...)``.  Every element sees the same operations in
the same order whatever the batch, so an episode's Q-values do not depend on which
other episodes run beside it, on the worker count or on the backend.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numba import njit

from shepherd2d.observation import Decision, Observation
from shepherd2d.teams import own_inputs, team_decision

ARCHITECTURE: tuple[int, ...] = (2, 12, 6, 3)
"""Layer widths: inputs, two hidden layers, outputs."""
ACTIVATION = "softsign"
ACTIONS = ("drive", "collect", "rest")
INPUTS = ("d_gcm_goal / diagonal", "d_far_gcm / diagonal")
LAYER_NAMES = ("fc1", "fc2", "fc3")


def _layer_shapes(arch: tuple[int, ...] = ARCHITECTURE) -> list[tuple[str, tuple[int, ...]]]:
    shapes: list[tuple[str, tuple[int, ...]]] = []
    for i, name in enumerate(LAYER_NAMES):
        n_in, n_out = arch[i], arch[i + 1]
        shapes.append((f"{name}.weight", (n_out, n_in)))
        shapes.append((f"{name}.bias", (n_out,)))
    return shapes


TENSOR_SHAPES: list[tuple[str, tuple[int, ...]]] = _layer_shapes()
"""Parameter tensors in the order they are laid out in a flat parameter vector."""
N_PARAMS = sum(math.prod(shape) for _, shape in TENSOR_SHAPES)
"""135 weights and biases."""
MAX_WEIGHT = 1e300
"""Largest magnitude of a weight or bias written or read (policy files, checkpoints,
searchers): the inputs are at most ~1.5 (distances over the diagonal) and the hidden
units lie in (-1, 1), so every unit's sum of at most 13 terms stays below 13 x 1.5 x
1e300 < 1.8e308 and the Q-values are finite; a weight of 1e308 would overflow to
infinity and decide nothing."""


INPUT_SCALE = 0.05
"""Typical size of the inputs' informative variation (fractions of the diagonal).

The clustering radius f_N is 0.02 of the diagonal in debie2021 and the GCM starts about
0.5 from the goal; good collect/drive switches sit at a straggler distance of 0.02-0.08.
"""


def init_scales() -> np.ndarray:
    """Standard deviation of each parameter at initialisation.

    LeCun scaling, 1/sqrt(fan_in), for every weight and bias, except that the first
    layer's weights are divided by :data:`INPUT_SCALE` as well: the inputs are small
    fractions of the diagonal, and a unit-scale first layer could hardly tell a flock
    spread over 0.02 of the diagonal from one over 0.08, so a mutation of sigma ~ 0.3
    could not place a decision boundary between them.  With this scale the initial
    population already holds varied boundaries in the inputs' useful range.
    """
    weights = dict(TENSOR_SHAPES)
    scales = []
    for name, shape in TENSOR_SHAPES:
        fan_in = weights[name.split(".")[0] + ".weight"][1]
        scale = 1.0 / math.sqrt(fan_in)
        if name == "fc1.weight":
            scale /= INPUT_SCALE
        scales.append(np.full(math.prod(shape), scale))
    return np.concatenate(scales)


def init_params(seed: int) -> np.ndarray:
    """Initial 135-vector from one seed: ``N(0, 1) * init_scales()`` from PCG64(seed).

    The same seed gives bit-identical parameters on any machine (numpy's PCG64 and its
    standard normal sampler are platform independent).
    """
    gen = np.random.Generator(np.random.PCG64(int(seed)))
    return gen.standard_normal(N_PARAMS) * init_scales()


def threshold_params(threshold: float) -> np.ndarray:
    """Strombom's rule (Eq. 1) written as this network: collect while the furthest sheep
    lies beyond ``threshold`` of the GCM (the second input, a fraction of the diagonal),
    else drive, never rest.

    One unit of each hidden layer carries ``softsign(g * (x_1 - threshold))`` with the gain
    g = 1 / :data:`INPUT_SCALE`; Q(collect) = +h, Q(drive) = -h, Q(rest) = -1; every other
    weight is zero.  Softsign is odd and increasing, so the argmax is collect exactly where
    ``x_1 > threshold`` and drive at or below it (a tie goes to drive, as Strombom's strict
    ">" does).  With ``threshold = f_N / diagonal`` the network takes Strombom's decisions
    (:func:`evolve.core.problem.strombom_weights`, tested step for step); it is the
    seeded start of the searchers (``start="strombom"``, docs/MODEL.md).
    """
    if not math.isfinite(threshold) or threshold < 0:
        raise ValueError(f"threshold: must be a finite fraction >= 0, got {threshold!r}")
    tensors = {name: np.zeros(shape) for name, shape in TENSOR_SHAPES}
    gain = 1.0 / INPUT_SCALE
    tensors["fc1.weight"][0, 1] = gain
    tensors["fc1.bias"][0] = -gain * threshold
    tensors["fc2.weight"][0, 0] = 1.0
    tensors["fc3.weight"][ACTIONS.index("drive"), 0] = -1.0
    tensors["fc3.weight"][ACTIONS.index("collect"), 0] = 1.0
    tensors["fc3.bias"][ACTIONS.index("rest")] = -1.0
    return flatten(tensors)


def unflatten(params: np.ndarray) -> dict[str, np.ndarray]:
    """Split ``(..., 135)`` parameters into named ``(..., out, in)`` / ``(..., out)`` arrays."""
    params = np.asarray(params, dtype=np.float64)
    if params.shape[-1] != N_PARAMS:
        raise ValueError(f"params: expected last dimension {N_PARAMS}, got {params.shape}")
    out, start = {}, 0
    lead = params.shape[:-1]
    for name, shape in TENSOR_SHAPES:
        size = math.prod(shape)
        out[name] = params[..., start : start + size].reshape(*lead, *shape)
        start += size
    return out


def flatten(tensors: Mapping[str, Any]) -> np.ndarray:
    """Inverse of :func:`unflatten` for one network."""
    return np.concatenate(
        [np.asarray(tensors[name], dtype=np.float64).reshape(-1) for name, _ in TENSOR_SHAPES]
    )


def checked_weights(
    params: np.ndarray, index: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """``(P, 135)`` float64 weights and the int64 episode -> row index, checked once here
    for both forms of the network (a bad shape would otherwise fail deep in the loops)."""
    params = np.atleast_2d(np.asarray(params, dtype=np.float64))
    if params.ndim != 2 or params.shape[1] != N_PARAMS:
        raise ValueError(f"params: expected shape (P, {N_PARAMS}), got {params.shape}")
    if not np.all(np.isfinite(params)):
        raise ValueError("params: weights must be finite")
    if np.abs(params).max(initial=0.0) > MAX_WEIGHT:
        raise ValueError(f"params: weights must lie within +-{MAX_WEIGHT:g}")
    if index is None:
        if params.shape[0] != 1:
            raise ValueError("index: needed when there is more than one weight vector")
        return params, None
    index = np.asarray(index, dtype=np.int64)
    if index.ndim != 1 or index.size == 0:
        raise ValueError("index: expected a non-empty 1-D episode -> row index")
    if index.min() < 0 or index.max() >= params.shape[0]:
        raise ValueError("index: row out of range")
    return params, index


class BatchedMLP:
    """Plain-numpy reference of the network for a batch of episodes, each with its own weights.

    :class:`NeuralPolicy` runs the compiled equivalent (``_forward``); the two agree bit
    for bit, which the tests check.

    ``params`` is ``(P, 135)``; ``index`` (length K) gives each episode's row.  With
    ``index=None`` and P == 1 one network serves any batch by broadcasting.  The layers
    are explicit multiply-adds in a fixed order (see the module docstring).
    """

    def __init__(self, params: np.ndarray, index: np.ndarray | None = None) -> None:
        params, index = checked_weights(params, index)
        rows = params if index is None else params[index]
        self.n_episodes = None if index is None else len(index)
        named = unflatten(rows)
        # Per layer: bias (K, 1, out) and one contiguous (K, 1, out) column per input.
        self.layers: list[tuple[np.ndarray, list[np.ndarray]]] = []
        for layer in LAYER_NAMES:
            w, b = named[f"{layer}.weight"], named[f"{layer}.bias"]
            cols = [np.ascontiguousarray(w[:, None, :, i]) for i in range(w.shape[-1])]
            self.layers.append((np.ascontiguousarray(b[:, None, :]), cols))

    def q_values(self, x: np.ndarray) -> np.ndarray:
        """``(K, M, 2)`` inputs -> ``(K, M, 3)`` Q-values."""
        h = np.asarray(x, dtype=np.float64)
        if self.n_episodes is not None and h.shape[0] != self.n_episodes:
            raise ValueError(
                f"observation: {h.shape[0]} episodes, the network was built for {self.n_episodes}"
            )
        last = len(self.layers) - 1
        for depth, (bias, cols) in enumerate(self.layers):
            acc = bias + cols[0] * h[..., 0:1]
            for i in range(1, len(cols)):
                acc += cols[i] * h[..., i : i + 1]
            if depth < last:
                denom = np.abs(acc)
                denom += 1.0
                acc /= denom
            h = acc
        return h


def _offsets() -> dict[str, int]:
    out, start = {}, 0
    for name, shape in TENSOR_SHAPES:
        out[name] = start
        start += math.prod(shape)
    return out


_OFF = _offsets()
_W1, _B1 = _OFF["fc1.weight"], _OFF["fc1.bias"]
_W2, _B2 = _OFF["fc2.weight"], _OFF["fc2.bias"]
_W3, _B3 = _OFF["fc3.weight"], _OFF["fc3.bias"]
_N0, _N1, _N2, _N3 = ARCHITECTURE


@njit(cache=True)
def _forward(
    x: np.ndarray, params: np.ndarray, index: np.ndarray, q: np.ndarray, choice: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Q-values and their argmax for every (episode, dog): the compiled form of BatchedMLP.

    Same operations in the same order as :class:`BatchedMLP` (no fast-math, so the
    compiler may not reassociate or fuse them): bit-identical results.
    """
    h1 = np.empty(_N1)
    h2 = np.empty(_N2)
    for k in range(x.shape[0]):
        row = index[k]
        for m in range(x.shape[1]):
            for j in range(_N1):
                a = params[row, _B1 + j]
                for i in range(_N0):
                    a += params[row, _W1 + _N0 * j + i] * x[k, m, i]
                h1[j] = a / (abs(a) + 1.0)
            for j in range(_N2):
                a = params[row, _B2 + j]
                for i in range(_N1):
                    a += params[row, _W2 + _N1 * j + i] * h1[i]
                h2[j] = a / (abs(a) + 1.0)
            best = 0
            for j in range(_N3):
                a = params[row, _B3 + j]
                for i in range(_N2):
                    a += params[row, _W3 + _N2 * j + i] * h2[i]
                q[k, m, j] = a
                if a > q[k, m, best]:
                    best = j
            choice[k, m] = best


class NeuralPolicy:
    """Argmax of the Q-network (Eq. 13); callable on an :class:`Observation`.

    ``params`` is one 135-vector (every episode uses it) or a ``(P, 135)`` matrix with
    ``index`` mapping each of the K episodes to its row (evolution).  One compiled pass
    per step serves the whole batch.
    """

    def __init__(
        self,
        params: np.ndarray,
        index: np.ndarray | None = None,
        *,
        name: str = "nn",
        metadata: dict[str, Any] | None = None,
    ) -> None:
        params, index = checked_weights(params, index)
        self.params = np.ascontiguousarray(params)
        self.index = None if index is None else np.ascontiguousarray(index).copy()
        self.name = name
        self.metadata = dict(metadata or {})
        self._buffers: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def _rows(self, k: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._buffers is None or self._buffers[1].shape != (k, m):
            if self.index is not None and len(self.index) != k:
                raise ValueError(
                    f"observation: {k} episodes, the policy was built for {len(self.index)}"
                )
            index = np.zeros(k, dtype=np.int64) if self.index is None else self.index
            self._buffers = (np.empty((k, m, ARCHITECTURE[-1])), np.empty((k, m), np.int64), index)
        return self._buffers

    def _evaluate(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The network on every dog's inputs: (Q-values, argmax, each dog's straggler).

        One dog: the paper's inputs, both distances over the diagonal.  Several dogs share
        the network, each feeding it its own view: the GCM's distance to the goal and its
        own share's straggler's distance to the GCM (:mod:`shepherd2d.teams`; for one dog
        these are the furthest sheep and its distance, the very same arrays)."""
        straggler, inputs = own_inputs(obs)
        x = np.ascontiguousarray(inputs)
        q, choice, index = self._rows(x.shape[0], x.shape[1])
        _forward(x, self.params, index, q, choice)
        return q, choice, straggler

    def q_values(self, obs: Observation) -> np.ndarray:
        """``(K, M, 3)`` Q-values for drive, collect, rest."""
        return self._evaluate(obs)[0].copy()

    def __call__(self, obs: Observation) -> Decision:
        """The argmax behaviour per dog; a dog sent to collect fetches its straggler (one
        dog: the furthest sheep), a driving one takes its place on the arc (one dog:
        Strombom's driving point)."""
        _, choice, straggler = self._evaluate(obs)
        return team_decision(obs, choice.copy(), straggler=straggler)

    def __getstate__(self) -> dict[str, Any]:
        return {
            "params": self.params,
            "index": self.index,
            "name": self.name,
            "metadata": self.metadata,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(
            state["params"],
            state["index"],
            name=state["name"],  # type: ignore[misc]
            metadata=state["metadata"],
        )


__all__ = [
    "ACTIONS",
    "ACTIVATION",
    "ARCHITECTURE",
    "INPUTS",
    "INPUT_SCALE",
    "LAYER_NAMES",
    "MAX_WEIGHT",
    "N_PARAMS",
    "TENSOR_SHAPES",
    "BatchedMLP",
    "NeuralPolicy",
    "checked_weights",
    "flatten",
    "init_params",
    "init_scales",
    "threshold_params",
    "unflatten",
]
