"""The learned dog: a network over the flock observation that chooses drive, collect or rest
(``learned:LEVEL``, ``learned:PATH``), trained by imitation of the lookahead oracle
(``python -m evolve.distill``).

Its input is :func:`shepherd2d.observation.flock_features` (where the flock heads, where the
dog stands, how spread the flock is, the sheep furthest from it, all perceived), never the
world; its output one score per behaviour, whose argmax (ties to the lower code) the dog
takes, collecting the sheep it perceives as furthest, as Strombom's collect does.

The network is an MLP with softsign hidden units and a linear output, evaluated by a
compiled kernel as explicit multiply-adds in a fixed order over each (episode, dog) row, in
float64: an episode's decision does not depend on which other episodes share its batch,
nor on the worker count (the reason :mod:`policies.mlp` gives for its own network holds
here too: softsign uses only correctly rounded operations, so torch's training forward
and this one agree to the rounding of a sum's order).

A learned-policy file is written with ``torch.save`` as a plain dict of a format marker and
version, a JSON string of metadata, the layer widths and the float64 parameters; it is
read like every policy file: the zip archive's CRCs first, then ``torch.load(...,
weights_only=True)``, then every entry checked against what the writer writes.
"""

from __future__ import annotations

import io
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from shepherd2d.fileio import write_bytes_atomic
from shepherd2d.observation import FLOCK_SHEEP, Decision, Observation, flock_features

from .errors import PolicyError

FILE_FORMAT = "shepherd2d-learned"
FILE_FORMAT_VERSION = 1
OBSERVATION = "flock"
MAX_WEIGHT = 1e300
"""Largest magnitude of a parameter written or read (every input lies in [-1, 1] and every
hidden unit in (-1, 1), so no sum of a layer overflows)."""
MAX_WIDTH = 4096
"""Widest layer a file may declare."""
MAX_LAYERS = 16
"""Most layers a file may declare."""
NAME = "learned"
PREFIX = "learned:"
_LEVEL = re.compile(r"^(?:[a-z]+-)?[0-9.]+$")
"""``learned:LEVEL``'s spelling of a shipped level: ``0.5`` or ``READING-0.5``."""
_SHIPPED_FILE = re.compile(r"^learned-(?:([a-z]+)-)?noise-([0-9]+\.[0-9]+)\.pt$")


def n_params(widths: Sequence[int]) -> int:
    """Weights and biases of an MLP of these layer widths."""
    return sum(widths[i + 1] * (widths[i] + 1) for i in range(len(widths) - 1))


@njit(cache=True)
def _forward(
    x: np.ndarray,
    params: np.ndarray,
    index: np.ndarray,
    widths: np.ndarray,
    scores: np.ndarray,
    choice: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Scores and their argmax for every (row, dog) of ``x`` (R, M, F), row ``k`` through
    network ``index[k]`` of ``params`` (P, n): per layer, ``h_j = ((b_j + w_j0 x_0) + w_j1
    x_1) + ...`` (weights row-major ``(out, in)``, then biases), softsign on every layer but
    the last."""
    layers = widths.shape[0] - 1
    widest = 0
    for i in range(widths.shape[0]):
        widest = max(widest, widths[i])
    a = np.empty(widest)
    b = np.empty(widest)
    for k in range(x.shape[0]):
        row = index[k]
        for m in range(x.shape[1]):
            for i in range(widths[0]):
                a[i] = x[k, m, i]
            at = 0
            for layer in range(layers):
                n_in, n_out = widths[layer], widths[layer + 1]
                bias = at + n_out * n_in
                for j in range(n_out):
                    s = params[row, bias + j]
                    for i in range(n_in):
                        s += params[row, at + n_in * j + i] * a[i]
                    b[j] = s if layer == layers - 1 else s / (abs(s) + 1.0)
                at = bias + n_out
                for j in range(n_out):
                    a[j] = b[j]
            best = 0
            for j in range(widths[layers]):
                scores[k, m, j] = a[j]
                if a[j] > a[best]:
                    best = j
            choice[k, m] = best


def checked_network(
    params: Any, widths: Any, where: str = "network"
) -> tuple[np.ndarray, np.ndarray]:
    """float64 parameters and int64 widths of an MLP, or a :class:`PolicyError` naming
    ``where`` and what is wrong (shape, count, finiteness, size)."""
    widths = np.asarray(widths)
    if widths.ndim != 1 or widths.dtype.kind not in "iu" or not 2 <= len(widths) <= MAX_LAYERS:
        raise PolicyError(f"{where}: widths must be 2..{MAX_LAYERS} whole numbers")
    if widths.min() < 1 or widths.max() > MAX_WIDTH:
        raise PolicyError(f"{where}: every layer's width must lie in 1..{MAX_WIDTH}")
    if widths[-1] != 3:
        raise PolicyError(f"{where}: the last layer must score 3 behaviours, not {widths[-1]}")
    params = np.asarray(params)
    if params.ndim != 1 or params.dtype.kind != "f":
        raise PolicyError(f"{where}: parameters must be a flat array of floats")
    expected = n_params([int(w) for w in widths])
    if params.shape[0] != expected:
        raise PolicyError(
            f"{where}: {params.shape[0]} parameters, widths {widths.tolist()} need {expected}"
        )
    params = np.ascontiguousarray(params, dtype=np.float64)
    if not np.all(np.isfinite(params)) or np.abs(params).max(initial=0.0) > MAX_WEIGHT:
        raise PolicyError(f"{where}: parameters must be finite and within +-{MAX_WEIGHT:g}")
    return params, np.ascontiguousarray(widths, dtype=np.int64)


class LearnedPolicy:
    """The learned dog (see the module docstring); callable on an :class:`Observation`.

    ``params``: the flat float64 parameters (per layer the ``(out, in)`` weights row-major,
    then the biases); ``widths``: inputs, hidden layers, 3.  ``n_dogs``: the team size it
    was trained for (the flock observation's width depends on it)."""

    def __init__(
        self,
        params: np.ndarray,
        widths: Sequence[int],
        *,
        n_dogs: int = 1,
        name: str = NAME,
        metadata: Mapping[str, Any] | None = None,
        index: np.ndarray | None = None,
    ) -> None:
        """``params``: one network's flat parameters, or ``(P, n)`` of P networks with
        ``index`` giving each episode's row (a searcher's whole generation in one world)."""
        params = np.asarray(params)
        rows = params[None, :] if params.ndim == 1 else params
        checked = [checked_network(r, np.asarray(widths))[0] for r in rows]
        self.params = np.ascontiguousarray(np.stack(checked))
        self.widths = checked_network(checked[0], np.asarray(widths))[1]
        if index is None:
            if self.params.shape[0] != 1:
                raise PolicyError(f"{name}: index: needed for more than one network")
            self.index: np.ndarray | None = None
        else:
            index = np.asarray(index)
            if index.ndim != 1 or index.dtype.kind not in "iu" or index.size == 0:
                raise PolicyError(f"{name}: index: expected a 1-D integer episode -> row map")
            if index.min() < 0 or index.max() >= self.params.shape[0]:
                raise PolicyError(f"{name}: index: row out of range")
            self.index = np.ascontiguousarray(index, dtype=np.int64)
        self.n_dogs = int(n_dogs)
        self.name = name
        self.metadata = dict(metadata or {})
        self._buffers: tuple[np.ndarray, np.ndarray] | None = None

    def scores(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(R, M, F)`` flock features -> ``(R, M, 3)`` scores and their ``(R, M)`` argmax."""
        x = np.ascontiguousarray(features, dtype=np.float64)
        if x.ndim != 3 or x.shape[2] != self.widths[0]:
            raise PolicyError(
                f"{self.name}: expects {self.widths[0]} flock features per dog (trained for "
                f"{self.n_dogs} dog(s)), got {x.shape[-1] if x.ndim else 0}"
            )
        shape = x.shape[:2]
        if self.index is not None and self.index.shape[0] != shape[0]:
            raise PolicyError(
                f"{self.name}: {shape[0]} episodes, the policy maps {self.index.shape[0]}"
            )
        if self._buffers is None or self._buffers[1].shape != shape:
            self._buffers = (np.empty((*shape, 3)), np.empty(shape, dtype=np.int64))
        scores, choice = self._buffers
        index = np.zeros(shape[0], dtype=np.int64) if self.index is None else self.index
        _forward(x, self.params, index, self.widths, scores, choice)
        return scores.copy(), choice.copy()

    def __call__(self, obs: Observation) -> Decision:
        if obs.dogs.shape[1] != self.n_dogs:
            raise PolicyError(
                f"{self.name}: trained for {self.n_dogs} dog(s), the world has {obs.dogs.shape[1]}"
            )
        _, choice = self.scores(flock_features(obs))
        return Decision(behaviour=choice, collect_index=obs.furthest)

    def __getstate__(self) -> dict[str, Any]:
        return {
            "params": self.params[0] if self.index is None else self.params,
            "index": self.index,
            "widths": self.widths,
            "n_dogs": self.n_dogs,
            "name": self.name,
            "metadata": self.metadata,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(  # type: ignore[misc]
            state["params"],
            state["widths"],
            n_dogs=state["n_dogs"],
            name=state["name"],
            metadata=state["metadata"],
            index=state.get("index"),
        )


# ---------------------------------------------------------------------- files


def learned_bytes(params: np.ndarray, widths: Sequence[int], metadata: Mapping[str, Any]) -> bytes:
    """A learned-policy file's bytes (checked first: what cannot be read back is refused)."""
    import torch

    params, widths_array = checked_network(params, np.asarray(widths))
    meta = dict(metadata)
    meta.setdefault("observation", OBSERVATION)
    meta.setdefault("flock_sheep", FLOCK_SHEEP)
    meta.setdefault("n_dogs", 1)
    buffer = io.BytesIO()
    torch.save(
        {
            "format": FILE_FORMAT,
            "version": FILE_FORMAT_VERSION,
            "metadata": json.dumps(meta, sort_keys=True, allow_nan=False),
            "widths": torch.from_numpy(widths_array.copy()),
            "params": torch.from_numpy(params.copy()),
        },
        buffer,
    )
    return buffer.getvalue()


def save_learned(
    path: str | Path, params: np.ndarray, widths: Sequence[int], metadata: Mapping[str, Any]
) -> None:
    """Write a learned-policy file atomically (a failed write leaves the old file)."""
    write_bytes_atomic(Path(path), learned_bytes(params, widths, metadata))


def trained_dir() -> Path:
    return Path(__file__).resolve().parent / "trained"


def shipped_file_name(level: str) -> str:
    """The file in ``policies/trained/`` of a shipped level: ``0.5`` (displacement reading)
    -> ``learned-noise-0.5.pt``, ``heading-0.5`` -> ``learned-heading-noise-0.5.pt``, the
    names ``evolve-distill --install`` writes."""
    reading, _, noise = level.rpartition("-")
    return f"learned-{reading + '-' if reading else ''}noise-{noise}.pt"


def shipped_learned_levels() -> list[str]:
    """The levels ``learned:LEVEL`` finds a file for in ``policies/trained/``: the
    displacement reading's as numbers (``0.5``), then any other reading's as
    ``READING-LEVEL`` (``heading-0.5``), each in numeric order."""
    found = []
    for path in trained_dir().glob("learned-*noise-*.pt"):
        match = _SHIPPED_FILE.match(path.name)
        if match and path.is_file():
            reading, noise = match.group(1) or "", match.group(2)
            found.append((reading, float(noise), f"{reading}-{noise}" if reading else noise))
    return [level for _, _, level in sorted(found)]


def resolve_learned_path(spec: str) -> Path:
    """The file ``learned:SPEC`` names: a shipped level spelled as shipped (``0.5`` ->
    ``policies/trained/learned-noise-0.5.pt``, ``heading-0.5`` ->
    ``learned-heading-noise-0.5.pt``; any other level is refused, listing them), else a
    path (relative: the current folder, then ``policies/trained/``)."""
    if _LEVEL.match(spec):
        shipped = shipped_learned_levels()
        if spec in shipped:
            return trained_dir() / shipped_file_name(spec)
        known = ", ".join(f"learned:{lv}" for lv in shipped) or "none"
        raise PolicyError(
            f"learned:{spec}: no shipped learned dog for that level (shipped: {known}; or "
            "give a file, learned:PATH)"
        )
    path = Path(spec)
    if path.is_absolute() or path.exists():
        return path
    inside = trained_dir() / path.name
    return inside if inside.is_file() and ".." not in path.parts else path


def read_learned_file(path: str | Path) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Parameters, widths and metadata of a learned-policy file, checked; a one-line
    :class:`PolicyError` naming the file and field otherwise."""
    from .policy_file import _read_metadata, load_tensors

    p = Path(path)
    where = str(p)
    if not p.is_file():
        raise PolicyError(f"{where}: no such learned-policy file")
    data = load_tensors(p, where, "learned-policy file")
    if not isinstance(data, dict) or data.get("format") != FILE_FORMAT:
        raise PolicyError(f"{where}: not a learned-policy file (format {FILE_FORMAT!r})")
    if data.get("version") != FILE_FORMAT_VERSION:
        raise PolicyError(
            f"{where}: version: expected {FILE_FORMAT_VERSION}, got {data.get('version')!r}"
        )
    meta = _read_metadata(data.get("metadata"), where)
    import torch

    widths, params = data.get("widths"), data.get("params")
    if not (isinstance(widths, torch.Tensor) and isinstance(params, torch.Tensor)):
        raise PolicyError(f"{where}: widths and params must be tensors")
    if params.dtype != torch.float64 or widths.dtype != torch.int64:
        raise PolicyError(f"{where}: params must be float64 and widths int64")
    params_array, widths_array = checked_network(params.numpy(), widths.numpy(), where)
    if meta.get("observation") != OBSERVATION or meta.get("flock_sheep") != FLOCK_SHEEP:
        raise PolicyError(
            f"{where}: observation: trained on {meta.get('observation')!r} with "
            f"{meta.get('flock_sheep')!r} sheep; this version reads {OBSERVATION!r} with "
            f"{FLOCK_SHEEP}"
        )
    dogs = meta.get("n_dogs")
    if isinstance(dogs, bool) or not isinstance(dogs, int) or not 1 <= dogs <= 64:
        raise PolicyError(f"{where}: n_dogs: expected a team size 1..64, got {dogs!r}")
    expected = 9 + 2 * FLOCK_SHEEP + 2 * (dogs - 1)
    if widths_array[0] != expected:
        raise PolicyError(
            f"{where}: widths: {widths_array[0]} inputs, the flock observation of {dogs} "
            f"dog(s) has {expected}"
        )
    return params_array, widths_array, meta


def load_learned(spec: str) -> LearnedPolicy:
    """``learned:SPEC`` as a :class:`LearnedPolicy` (see :func:`resolve_learned_path`)."""
    if spec == "":
        raise PolicyError("learned:: give a shipped level (learned:0.5) or a file")
    path = resolve_learned_path(spec)
    params, widths, meta = read_learned_file(path)
    return LearnedPolicy(
        params, widths, n_dogs=meta["n_dogs"], name=f"learned:{spec}", metadata=meta
    )


__all__ = [
    "FILE_FORMAT",
    "LearnedPolicy",
    "checked_network",
    "learned_bytes",
    "load_learned",
    "n_params",
    "read_learned_file",
    "resolve_learned_path",
    "save_learned",
    "shipped_learned_levels",
]
