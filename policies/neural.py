"""The neuro-evolved dog policy: an MLP 2 -> 12 -> 6 -> 3 giving Q-values (Section III).

Input: the paper's two state variables, ``Observation.features`` -- distance GCM -> goal
and distance furthest sheep -> GCM, both over the paddock diagonal.  Output: one
Q-value per behaviour (drive, collect, rest); every step each dog takes the argmax
(Eq. 13; a tie goes to the lower index) and collects the furthest sheep.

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

Policy files (``best.pt``) are written with ``torch.save`` as a plain dict: a JSON string
of metadata and a dict of float64 tensors.  :func:`load_policy` reads them with
``torch.load(..., weights_only=True)``, which refuses any pickled object other than
tensors and plain containers, so loading never runs code from the file.
"""

from __future__ import annotations

import io
import json
import math
import re
import warnings
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from shepherd2d.observation import Decision, Observation

from . import PolicyError

ARCHITECTURE: tuple[int, ...] = (2, 12, 6, 3)
"""Layer widths: inputs, two hidden layers, outputs."""
ACTIVATION = "softsign"
ACTIONS = ("drive", "collect", "rest")
INPUTS = ("d_gcm_goal / diagonal", "d_far_gcm / diagonal")
FILE_FORMAT = "shepherd2d-policy"
FILE_FORMAT_VERSION = 1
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


def softsign(x: np.ndarray) -> np.ndarray:
    return x / (1.0 + np.abs(x))


class BatchedMLP:
    """Plain-numpy reference of the network for a batch of episodes, each with its own weights.

    :class:`NeuralPolicy` runs the compiled equivalent (``_forward``); the two agree bit
    for bit, which the tests check.

    ``params`` is ``(P, 135)``; ``index`` (length K) gives each episode's row.  With
    ``index=None`` and P == 1 one network serves any batch by broadcasting.  The layers
    are explicit multiply-adds in a fixed order (see the module docstring).
    """

    def __init__(self, params: np.ndarray, index: np.ndarray | None = None) -> None:
        params = np.atleast_2d(np.asarray(params, dtype=np.float64))
        if params.ndim != 2 or params.shape[1] != N_PARAMS:
            raise ValueError(f"params: expected shape (P, {N_PARAMS}), got {params.shape}")
        if not np.all(np.isfinite(params)):
            raise ValueError("params: weights must be finite")
        if index is None:
            if params.shape[0] != 1:
                raise ValueError("index: needed when there is more than one weight vector")
            rows = params
        else:
            index = np.asarray(index, dtype=np.int64)
            if index.ndim != 1 or index.size == 0:
                raise ValueError("index: expected a non-empty 1-D episode -> row index")
            if index.min() < 0 or index.max() >= params.shape[0]:
                raise ValueError("index: row out of range")
            rows = params[index]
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
        self.params = np.ascontiguousarray(np.atleast_2d(np.asarray(params, dtype=np.float64)))
        if self.params.ndim != 2 or self.params.shape[1] != N_PARAMS:
            raise ValueError(f"params: expected shape (P, {N_PARAMS}), got {self.params.shape}")
        if not np.all(np.isfinite(self.params)):
            raise ValueError("params: weights must be finite")
        if index is None:
            if self.params.shape[0] != 1:
                raise ValueError("index: needed when there is more than one weight vector")
            self.index = None
        else:
            self.index = np.ascontiguousarray(index, dtype=np.int64).copy()
            if self.index.ndim != 1 or self.index.size == 0:
                raise ValueError("index: expected a non-empty 1-D episode -> row index")
            if self.index.min() < 0 or self.index.max() >= self.params.shape[0]:
                raise ValueError("index: row out of range")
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

    def q_values(self, obs: Observation) -> np.ndarray:
        """``(K, M, 3)`` Q-values for drive, collect, rest."""
        x = np.ascontiguousarray(obs.features, dtype=np.float64)
        q, choice, index = self._rows(x.shape[0], x.shape[1])
        _forward(x, self.params, index, q, choice)
        return q.copy()

    def __call__(self, obs: Observation) -> Decision:
        x = np.ascontiguousarray(obs.features, dtype=np.float64)
        q, choice, index = self._rows(x.shape[0], x.shape[1])
        _forward(x, self.params, index, q, choice)
        return Decision(behaviour=choice.copy(), collect_index=obs.furthest)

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


# ---------------------------------------------------------------------- torch module


def _make_qnetwork_class() -> type:
    import torch
    from torch import nn

    class QNetwork(nn.Module):
        """The same network as a torch module (fc1, fc2, fc3 ``nn.Linear`` layers).

        ``forward`` uses the same explicit multiply-add order as :class:`BatchedMLP`, so
        in float64 it gives bit-identical Q-values; its ``state_dict`` is what policy
        files store.
        """

        def __init__(self) -> None:
            super().__init__()
            a = ARCHITECTURE
            self.fc1 = nn.Linear(a[0], a[1], dtype=torch.float64)
            self.fc2 = nn.Linear(a[1], a[2], dtype=torch.float64)
            self.fc3 = nn.Linear(a[2], a[3], dtype=torch.float64)

        @classmethod
        def from_params(cls, params: np.ndarray) -> QNetwork:
            net = cls()
            named = unflatten(np.asarray(params, dtype=np.float64).reshape(N_PARAMS))
            net.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in named.items()})
            return net

        def to_params(self) -> np.ndarray:
            return flatten({k: v.detach().cpu().numpy() for k, v in self.state_dict().items()})

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            h = x.to(torch.float64)
            layers = (self.fc1, self.fc2, self.fc3)
            for depth, layer in enumerate(layers):
                w, b = layer.weight, layer.bias
                acc = b + w[:, 0] * h[..., 0:1]
                for i in range(1, w.shape[1]):
                    acc = acc + w[:, i] * h[..., i : i + 1]
                if depth < len(layers) - 1:
                    acc = acc / (1.0 + acc.abs())
                h = acc
            return h

    return QNetwork


_QNETWORK: type | None = None


def __getattr__(name: str) -> Any:  # QNetwork is built on first use: torch loads slowly
    global _QNETWORK
    if name == "QNetwork":
        if _QNETWORK is None:
            _QNETWORK = _make_qnetwork_class()
        return _QNETWORK
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ---------------------------------------------------------------------- policy files


def policy_bytes(params: np.ndarray, metadata: Mapping[str, Any]) -> bytes:
    """The bytes of a policy file (deterministic: same inputs, same bytes)."""
    import torch

    params = np.asarray(params, dtype=np.float64).reshape(-1)
    if params.shape != (N_PARAMS,) or not np.all(np.isfinite(params)):
        raise ValueError(f"params: expected {N_PARAMS} finite values")
    meta = {
        "architecture": list(ARCHITECTURE),
        "activation": ACTIVATION,
        "inputs": list(INPUTS),
        "outputs": list(ACTIONS),
        **dict(metadata),
    }
    meta.setdefault("shepherd2d_version", _version())
    payload = {
        "format": FILE_FORMAT,
        "format_version": FILE_FORMAT_VERSION,
        "metadata": json.dumps(meta, sort_keys=True, allow_nan=False),
        "state_dict": {k: torch.from_numpy(v.copy()) for k, v in unflatten(params).items()},
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return buffer.getvalue()


def save_policy(path: str | Path, params: np.ndarray, metadata: Mapping[str, Any]) -> None:
    """Write a policy file atomically (a reader never sees half a file).

    ``metadata`` should carry at least the noise levels, seed, fitness and
    ``Scenario.to_dict()``; architecture, activation and project version are added.
    """
    from shepherd2d.fileio import atomic_path

    data = policy_bytes(params, metadata)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _version() -> str:
    import shepherd2d

    return shepherd2d.__version__


_CODE_OPCODES = frozenset(
    {"GLOBAL", "STACK_GLOBAL", "REDUCE", "INST", "OBJ", "NEWOBJ", "NEWOBJ_EX", "BUILD"}
)


def _pickle_imports_code(path: Path) -> bool:
    """Whether a raw pickle names callables to import or call (read with pickletools,
    which parses opcodes without executing anything); False for bytes that are no pickle."""
    import pickletools

    try:
        return any(op.name in _CODE_OPCODES for op, _, _ in pickletools.genops(path.read_bytes()))
    except Exception:  # not a pickle at all: corrupt, not dangerous
        return False


def read_policy_file(path: str | Path) -> tuple[np.ndarray, dict[str, Any]]:
    """Parameters (135,) and metadata of a policy file; :class:`PolicyError` if unusable."""
    import pickle

    import torch

    p = Path(path)
    where = str(path)
    if not p.exists():
        raise PolicyError(f"{where}: no such policy file")
    if not p.is_file():
        raise PolicyError(f"{where}: not a file")
    try:
        with warnings.catch_warnings():  # torch warns about pickle protocols on stderr
            warnings.simplefilter("ignore")
            payload = torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "Unsupported global" in str(exc) or _pickle_imports_code(p):
            raise PolicyError(
                f"{where}: refused: the file holds Python objects other than tensors "
                f"(loading it could run code)"
            ) from None
        raise PolicyError(f"{where}: corrupt or not a policy file") from None
    except Exception:  # torch raises RuntimeError, EOFError, ValueError, ... on junk
        raise PolicyError(f"{where}: corrupt, truncated or not a policy file") from None
    if not isinstance(payload, dict) or payload.get("format") != FILE_FORMAT:
        raise PolicyError(f"{where}: not a shepherd2d policy file (no '{FILE_FORMAT}' marker)")
    version = payload.get("format_version")
    if version != FILE_FORMAT_VERSION:
        raise PolicyError(
            f"{where}: file format version {version!r}, this version reads {FILE_FORMAT_VERSION}"
        )
    try:
        meta = json.loads(payload.get("metadata"))
    except (TypeError, ValueError):
        raise PolicyError(f"{where}: metadata is not a JSON string") from None
    if not isinstance(meta, dict):
        raise PolicyError(f"{where}: metadata is not a JSON object")
    arch = meta.get("architecture")
    if arch != list(ARCHITECTURE):
        want = "-".join(map(str, ARCHITECTURE))
        raise PolicyError(f"{where}: architecture {arch!r} does not match the {want} network")
    if meta.get("activation") != ACTIVATION:
        raise PolicyError(
            f"{where}: activation {meta.get('activation')!r}, expected {ACTIVATION!r}"
        )
    tensors = payload.get("state_dict")
    if not isinstance(tensors, dict):
        raise PolicyError(f"{where}: no state_dict of tensors")
    expected = dict(TENSOR_SHAPES)
    extra = sorted(set(tensors) - set(expected))
    if extra:
        raise PolicyError(f"{where}: unexpected tensor {extra[0]!r}")
    arrays = {}
    for name, shape in TENSOR_SHAPES:
        t = tensors.get(name)
        if not isinstance(t, torch.Tensor):
            raise PolicyError(f"{where}: missing tensor {name!r}")
        if tuple(t.shape) != shape:
            raise PolicyError(
                f"{where}: tensor {name!r} has shape {tuple(t.shape)}, expected {shape}"
            )
        if not t.is_floating_point():
            raise PolicyError(f"{where}: tensor {name!r} is {t.dtype}, expected floating point")
        arr = t.detach().to(torch.float64).numpy()
        if not np.all(np.isfinite(arr)):
            raise PolicyError(f"{where}: tensor {name!r} has non-finite values")
        arrays[name] = arr
    return flatten(arrays), meta


_ALIAS = re.compile(r"^\d+(\.\d+)?$")


def trained_dir() -> Any:
    """Folder of the policies shipped with the package (``policies/trained``)."""
    return resources.files("policies") / "trained"


def resolve_policy_path(spec: str) -> Path:
    """``PATH`` as given, or a noise level alias ``0.6`` -> ``policies/trained/noise-0.6.pt``."""
    if not _ALIAS.match(spec):
        return Path(spec)
    level = float(spec)
    names = dict.fromkeys([f"noise-{spec}.pt", f"noise-{level:.1f}.pt", f"noise-{level:g}.pt"])
    folder = trained_dir()
    for name in names:
        candidate = folder / name
        if candidate.is_file():
            return Path(str(candidate))
    try:
        shipped = sorted(p.name for p in folder.iterdir() if p.name.endswith(".pt"))
    except (FileNotFoundError, NotADirectoryError, OSError):
        shipped = []
    known = ", ".join(shipped) if shipped else "none"
    raise PolicyError(
        f"nn:{spec}: no trained policy for noise {spec} in the package "
        f"(policies/trained/noise-{level:.1f}.pt; shipped: {known})"
    )


def load_policy(path: str | Path) -> NeuralPolicy:
    """A :class:`NeuralPolicy` from a policy file or a shipped noise-level alias."""
    spec = str(path)
    if spec == "":
        raise PolicyError("nn:: give a policy file, e.g. nn:runs/noise-0.6-seed-0/best.pt")
    real = resolve_policy_path(spec)
    params, meta = read_policy_file(real)
    return NeuralPolicy(params, name=f"nn:{spec}", metadata=meta)


__all__ = [
    "ACTIONS",
    "ACTIVATION",
    "ARCHITECTURE",
    "N_PARAMS",
    "BatchedMLP",
    "NeuralPolicy",
    "flatten",
    "init_params",
    "init_scales",
    "load_policy",
    "policy_bytes",
    "read_policy_file",
    "resolve_policy_path",
    "save_policy",
    "unflatten",
]
