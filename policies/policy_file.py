"""Policy files (``best.pt``): writing, reading safely, and the shipped noise-level aliases.

``nn:0.6`` names the shipped ``policies/trained/noise-0.6.pt`` (only the exact text of a
shipped level; see :func:`resolve_policy_path`); ``nn:PATH`` a file, relative paths
looked up in the current folder, then in the package's ``policies/trained/``.

A policy file is written with ``torch.save`` as a plain dict: a format marker and version,
a JSON string of metadata and a dict of float64 tensors.  :func:`read_policy_file` checks
the zip archive's every CRC first (:func:`check_archive`: ``torch.load`` does not, so
flipped bytes in a tensor would load as other weights), then reads it with
``torch.load(..., weights_only=True)``, which refuses any pickled object other than
tensors and plain containers, so loading never runs code from the file; every tensor and
metadata entry is then checked against what the writer writes.  torch is
imported inside the functions: only reading or writing a file pays for it.
"""

from __future__ import annotations

import io
import json
import re
import warnings
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from shepherd2d.fileio import format_problem, write_bytes_atomic

from .errors import PolicyError
from .mlp import (
    ACTIONS,
    ACTIVATION,
    ARCHITECTURE,
    INPUTS,
    MAX_WEIGHT,
    N_PARAMS,
    TENSOR_SHAPES,
    NeuralPolicy,
    flatten,
)

FILE_FORMAT = "shepherd2d-policy"
FILE_FORMAT_VERSION = 1
MAX_METADATA_CHARS = 1_000_000
"""Longest metadata text read (an evolved network's is about 2,500 characters)."""
MAX_METADATA_DEPTH = 64
"""Deepest nesting of lists and objects in the metadata read (an evolved network's is 4):
Python's JSON parser recurses once per level, so a file nesting 200,000 levels would
otherwise end in a RecursionError."""


def json_depth(text: str) -> int:
    """How deeply the arrays and objects of a JSON text nest (a linear scan that skips
    strings; it does not check that the text is JSON)."""
    depth = deepest = 0
    in_string = escaped = False
    for char in text:
        if in_string:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == '"':
                in_string = False
        elif char == '"':
            in_string = True
        elif char in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif char in "]}":
            depth -= 1
    return deepest


def _read_metadata(text: Any, where: str) -> dict[str, Any]:
    """The metadata JSON object of a policy file, bounded in size and depth."""
    if not isinstance(text, str):
        raise PolicyError(f"{where}: metadata is not a JSON string")
    if len(text) > MAX_METADATA_CHARS:
        raise PolicyError(
            f"{where}: metadata of {len(text)} characters, more than the {MAX_METADATA_CHARS} read"
        )
    depth = json_depth(text)
    if depth > MAX_METADATA_DEPTH:
        raise PolicyError(
            f"{where}: metadata nests {depth} levels deep, more than the {MAX_METADATA_DEPTH} read"
        )
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError):
        raise PolicyError(f"{where}: metadata is not a JSON string") from None
    if not isinstance(meta, dict):
        raise PolicyError(f"{where}: metadata is not a JSON object")
    return meta


def policy_bytes(params: np.ndarray, metadata: Mapping[str, Any]) -> bytes:
    """The bytes of a policy file (deterministic: same inputs, same bytes)."""
    import torch

    from .torch_net import state_dict

    params = np.asarray(params, dtype=np.float64).reshape(-1)
    if params.shape != (N_PARAMS,) or not np.all(np.isfinite(params)):
        raise ValueError(f"params: expected {N_PARAMS} finite values")
    if np.abs(params).max() > MAX_WEIGHT:
        raise ValueError(f"params: weights must lie within +-{MAX_WEIGHT:g}")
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
        "state_dict": state_dict(params),
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return buffer.getvalue()


def save_policy(path: str | Path, params: np.ndarray, metadata: Mapping[str, Any]) -> None:
    """Write a policy file atomically (a reader never sees half a file).

    ``metadata`` should carry at least the noise levels, seed, fitness and
    ``Scenario.to_dict()``; architecture, activation and project version are added.
    """
    write_bytes_atomic(path, policy_bytes(params, metadata))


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


MAX_FILE_BYTES = 256 * 2**20
"""Largest policy or actor file read (an evolved network's is ~6 KB, the widest actor an
actor file may hold, 8 layers of 1024, about 32 MB)."""


def check_archive(p: Path, where: str, what: str) -> None:
    """:class:`PolicyError` in one line unless ``p`` is an intact zip archive of the size a
    policy file has (what ``torch.save`` writes): every record's CRC-32 is checked, since
    ``torch.load`` reads the tensors' bytes without, so flipped bytes would load as other
    weights.  A file that is no zip archive is refused as well, and one that is a pickle
    naming code as such (read with pickletools, nothing run)."""
    import zipfile
    import zlib

    size = p.stat().st_size
    if size > MAX_FILE_BYTES:
        raise PolicyError(
            f"{where}: {size} bytes, more than a {what} may have ({MAX_FILE_BYTES} bytes)"
        )
    if not zipfile.is_zipfile(p):
        if _pickle_imports_code(p):
            raise PolicyError(
                f"{where}: refused: the file holds Python objects other than tensors "
                f"(loading it could run code)"
            )
        raise PolicyError(
            f"{where}: corrupt, truncated or not a {what} (not the zip archive torch.save writes)"
        )
    try:
        with zipfile.ZipFile(p) as archive:
            if sum(info.file_size for info in archive.infolist()) > MAX_FILE_BYTES:
                raise PolicyError(f"{where}: its records unpack to more than a {what} may hold")
            bad = archive.testzip()
    except PolicyError:
        raise
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, RuntimeError,
            NotImplementedError) as exc:  # fmt: skip
        raise PolicyError(f"{where}: corrupt {what} ({type(exc).__name__})") from None
    if bad is not None:
        raise PolicyError(f"{where}: corrupt {what}: record {bad!r} fails its CRC-32 check")


def load_tensors(p: Path, where: str, what: str) -> Any:
    """What ``torch.load(p, weights_only=True)`` reads (tensors, plain containers), or
    :class:`PolicyError` in one line naming ``where``: a missing file, a folder, a pickle
    that carries code (refused unrun), or a corrupt or truncated ``what``."""
    import pickle

    import torch

    if not p.exists():
        raise PolicyError(f"{where}: no such {what}")
    if not p.is_file():
        raise PolicyError(f"{where}: not a file")
    check_archive(p, where, what)
    try:
        with warnings.catch_warnings():  # torch warns about pickle protocols on stderr
            warnings.simplefilter("ignore")
            return torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "Unsupported global" in str(exc) or _pickle_imports_code(p):
            raise PolicyError(
                f"{where}: refused: the file holds Python objects other than tensors "
                f"(loading it could run code)"
            ) from None
        raise PolicyError(f"{where}: corrupt or not a {what}") from None
    except Exception:  # torch raises RuntimeError, EOFError, ValueError, ... on junk
        raise PolicyError(f"{where}: corrupt, truncated or not a {what}") from None


def read_policy_file(path: str | Path) -> tuple[np.ndarray, dict[str, Any]]:
    """Parameters (135,) and metadata of a policy file; :class:`PolicyError` if unusable."""
    import torch

    where = str(path)
    payload = load_tensors(Path(path), where, "policy file")
    problem = format_problem(
        payload, marker=FILE_FORMAT, version=FILE_FORMAT_VERSION, what="shepherd2d policy file"
    )
    if problem is not None:
        raise PolicyError(f"{where}: {problem}")
    meta = _read_metadata(payload.get("metadata"), where)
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
        if t.layout != torch.strided or t.is_quantized or t.device.type != "cpu":
            raise PolicyError(
                f"{where}: tensor {name!r} is not a dense tensor of numbers "
                f"({t.layout}, {t.device.type}{', quantized' if t.is_quantized else ''})"
            )
        if tuple(t.shape) != shape:
            raise PolicyError(
                f"{where}: tensor {name!r} has shape {tuple(t.shape)}, expected {shape}"
            )
        if not t.is_floating_point():
            raise PolicyError(f"{where}: tensor {name!r} is {t.dtype}, expected floating point")
        try:
            arr = t.detach().to(torch.float64).numpy()
        except (RuntimeError, TypeError, ValueError):  # a tensor subclass torch cannot convert
            raise PolicyError(f"{where}: tensor {name!r} cannot be read as numbers") from None
        if not np.all(np.isfinite(arr)):
            raise PolicyError(f"{where}: tensor {name!r} has non-finite values")
        if np.abs(arr).max(initial=0.0) > MAX_WEIGHT:
            raise PolicyError(
                f"{where}: tensor {name!r} has a value beyond +-{MAX_WEIGHT:g} (a network "
                "could not compute with it)"
            )
        arrays[name] = arr
    check_metadata(meta, where)
    return flatten(arrays), meta


def _nonneg_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _finite(v: Any) -> bool:
    import math

    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _share(v: Any) -> bool:
    return _finite(v) and 0.0 <= v <= 1.0


def _fitness(v: Any) -> bool:
    return _finite(v) and v <= 2.0


def _noise(v: Any) -> bool:
    # the reading's name is checked by whoever builds a scenario from it (ModelParams);
    # policies import only the simulator's contracts (tests/test_layers.py)
    return (
        isinstance(v, dict)
        and _share(v.get("actuation"))
        and _share(v.get("perception"))
        and isinstance(v.get("model", "displacement"), str)
    )


def _validation(v: Any) -> bool:
    return (
        isinstance(v, dict)
        and _nonneg_int(v.get("episodes"))
        and _fitness(v.get("fitness"))
        and _share(v.get("success_rate"))
        and _finite(v.get("mean_steps"))
        and v["mean_steps"] >= 0
    )


METADATA_CHECKS: dict[str, tuple[Any, str]] = {
    "inputs": (lambda v: v == list(INPUTS), f"the inputs {list(INPUTS)}"),
    "outputs": (lambda v: v == list(ACTIONS), f"the outputs {list(ACTIONS)}"),
    "noise": (_noise, "actuation and perception levels in [0, 1] and a noise reading"),
    "seed": (_nonneg_int, "a whole number >= 0"),
    "fitness": (_fitness, "a finite Eq. 14 fitness, at most 2"),
    "generation": (lambda v: _nonneg_int(v) and v >= 1, "a whole number >= 1"),
    "success_rate": (_share, "a share in [0, 1]"),
    "episode_seeds": (
        lambda v: isinstance(v, list) and all(_nonneg_int(s) for s in v),
        "a list of seeds",
    ),
    "chain": (
        lambda v: isinstance(v, list) and v and all(_nonneg_int(s) and s < 2**32 for s in v),
        "a seed chain",
    ),
    "sigma": (lambda v: _finite(v) and 0 < v <= 10, "a number in (0, 10]"),
    "scenario": (lambda v: isinstance(v, dict), "a scenario"),
    "dogs": (lambda v: _nonneg_int(v) and v >= 1, "a whole number >= 1"),
    "validation": (_validation, "the validation's episodes, fitness, success and steps"),
    "flagged": (lambda v: isinstance(v, bool), "true or false"),
    "shepherd2d_version": (lambda v: isinstance(v, str), "a version"),
}
"""What :func:`policy_bytes`'s callers (:func:`evolve.watch.checkpoint.best_metadata`)
write under each metadata key that a reader may use: a file whose value is anything else
is refused, naming the key (keys a writer may leave out are checked when present)."""


def check_metadata(meta: dict[str, Any], where: str) -> None:
    """:class:`PolicyError` naming the first metadata entry that is not what the writers
    write (:data:`METADATA_CHECKS`); ``inputs`` and ``outputs`` must be there."""
    for key in ("inputs", "outputs"):
        if key not in meta:
            raise PolicyError(f"{where}: metadata has no {key!r}")
    for key, (ok, what) in METADATA_CHECKS.items():
        if key in meta and not ok(meta[key]):
            raise PolicyError(
                f"{where}: metadata {key!r} is {shown_value(meta[key])}, expected {what}"
            )


def shown_value(value: Any) -> str:
    """A metadata value as an error shows it (at most 60 characters)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")
"""Text that reads as a number: a noise-level alias, never a file name."""
_SHIPPED = re.compile(r"^noise-(\d+(?:\.\d+)?)\.pt$")
"""A shipped policy file, ``noise-LEVEL.pt``."""
_TRAINED_PREFIX = ("policies", "trained")


def trained_dir() -> Any:
    """Folder of the policies shipped with the package (``policies/trained``)."""
    return resources.files("policies") / "trained"


def shipped_levels() -> list[str]:
    """The noise levels of the shipped policies, as their file names spell them
    (``["0.0", "0.1", ..., "1.0"]``), in numeric order."""
    try:
        names = [p.name for p in trained_dir().iterdir() if p.is_file()]
    except (FileNotFoundError, NotADirectoryError, OSError):
        names = []
    levels = [m.group(1) for m in map(_SHIPPED.match, names) if m]
    return sorted(levels, key=float)


def resolve_policy_path(spec: str) -> Path:
    """The file ``nn:SPEC`` names.

    - A number ``N`` or ``noise-N`` is a shipped level, spelled exactly as in its file
      name: ``0.6`` and ``noise-0.6`` -> ``policies/trained/noise-0.6.pt``.  Any other
      number (``0.61``, ``0.60``, ``.6``, ``1``) is a :class:`PolicyError` listing the
      shipped levels: a number is never rounded to a neighbour, nor read as a file name.
    - A path: absolute as given; relative, looked up in the current folder first, then in
      the package's ``policies/trained/`` folder (with or without that leading
      ``policies/trained/``), so ``nn:policies/trained/noise-0.6.pt`` works from any
      folder (and ``nn:noise-0.6.pt`` too, unless the current folder has that file).  A
      path found nowhere is returned as given (reading it then reports it).
    """
    folder = trained_dir()
    level = spec.removeprefix("noise-")
    if _NUMBER.match(level):
        levels = shipped_levels()
        if level in levels:
            return Path(str(folder / f"noise-{level}.pt"))
        known = ", ".join(f"nn:{lv}" for lv in levels) if levels else "none"
        raise PolicyError(
            f"nn:{spec}: no shipped policy policies/trained/noise-{level}.pt (levels are "
            f"spelled as shipped, shipped: {known}; or give a policy file, nn:PATH)"
        )
    path = Path(spec)
    if path.is_absolute() or path.exists():
        return path
    parts = path.parts
    inside = parts[len(_TRAINED_PREFIX) :] if parts[:2] == _TRAINED_PREFIX else parts
    if inside and ".." not in inside:
        candidate = folder.joinpath(*inside)
        if candidate.is_file():
            return Path(str(candidate))
    return path


def load_policy(path: str | Path) -> NeuralPolicy:
    """A :class:`NeuralPolicy` from a policy file or a shipped noise-level alias."""
    spec = str(path)
    if spec == "":
        raise PolicyError("nn:: give a policy file, e.g. nn:runs/noise-0.6-seed-0/best.pt")
    real = resolve_policy_path(spec)
    if not real.is_absolute() and not real.exists():
        raise PolicyError(
            f"{spec}: no such policy file (looked in the current folder and in the "
            f"package's policies/trained/)"
        )
    params, meta = read_policy_file(real)
    return NeuralPolicy(params, name=f"nn:{spec}", metadata=meta)


__all__ = [
    "FILE_FORMAT",
    "FILE_FORMAT_VERSION",
    "MAX_METADATA_CHARS",
    "MAX_METADATA_DEPTH",
    "json_depth",
    "load_policy",
    "policy_bytes",
    "read_policy_file",
    "resolve_policy_path",
    "save_policy",
    "shipped_levels",
    "trained_dir",
]
