"""One decorator for every compiled kernel, with a cache that cannot go stale.

numba's ``cache=True`` stamps a cached kernel with the modification time of the file
that defines it, not of the files its callees live in: after an edit to
``geometry.py`` a kernel in ``sheep.py`` would still load its old machine code.  So
every kernel of the simulator is cached in a folder named after a hash of the
sources of all kernel modules (``KERNEL_MODULES``): any edit to any of them selects
a fresh folder and everything is recompiled once.  The folder lies under
``$NUMBA_CACHE_DIR`` when that is set, else in the package's ``__pycache__`` (or
``~/.cache/shepherd2d`` when the package folder is read-only).  numba's global
setting is changed only while a kernel of ours is being decorated.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TypeVar

import numba
from numba import cfunc as _numba_cfunc
from numba import njit

F = TypeVar("F", bound=Callable[..., Any])

KERNEL_MODULES = (
    "random_streams",
    "geometry",
    "neighbours",
    "perception",
    "route",
    "terrain",
    "planner",
    "dogs",
    "sheep",
    "physics",
    "episode_state",
    "_engine/layout",
    "_engine/native",
    "_engine/bulk_io",
    "_engine/capture",
    "_engine/restore",
    "metrics",
    "displacements",
    "kernel_params",
    "render/sprites",
)
"""Modules of this package that hold compiled kernels or the constants they read."""

_PACKAGE = Path(__file__).resolve().parent


def sources_key(paths: Iterable[Path]) -> str:
    """A short hash of the given files' bytes (their order matters, not their times)."""
    digest = hashlib.sha256()
    for path in paths:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir() -> Path:
    """Where the kernels of the current sources are cached."""
    key = sources_key(_PACKAGE / f"{name}.py" for name in KERNEL_MODULES)
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user) / f"shepherd2d-{key}"
    local = _PACKAGE / "__pycache__"
    if os.access(_PACKAGE, os.W_OK) and (not local.exists() or os.access(local, os.W_OK)):
        return local / f"numba-{key}"
    return Path.home() / ".cache" / "shepherd2d" / f"numba-{key}"


CACHE_DIR = str(cache_dir())


def jit(**options: Any) -> Callable[[F], F]:
    """``numba.njit(cache=True, **options)`` caching into :data:`CACHE_DIR`."""

    def decorate(function: F) -> F:
        previous = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = CACHE_DIR
        try:
            return njit(cache=True, **options)(function)  # type: ignore[no-any-return]
        finally:
            numba.config.CACHE_DIR = previous

    return decorate


def cfunc(signature: Any) -> Callable[[F], Any]:
    """``numba.cfunc(signature, cache=True)`` caching into :data:`CACHE_DIR`: a C callback
    (its ``.address`` handed to the engine)."""

    def decorate(function: F) -> Any:
        previous = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = CACHE_DIR
        try:
            return _numba_cfunc(signature, cache=True)(function)
        finally:
            numba.config.CACHE_DIR = previous

    return decorate
