"""Where the simulator's compiled kernels are cached, and whether they are there yet,
without importing numba (so that a command can say so before its heavy imports).

numba's ``cache=True`` stamps a cached kernel with the modification time of the file
that defines it, not of the files its callees live in: after an edit to
``geometry.py`` a kernel in ``sheep.py`` would still load its old machine code.  So
every kernel of the simulator is cached in a folder named after a hash of the
sources of all kernel modules (``KERNEL_MODULES``): any edit to any of them selects
a fresh folder and everything is recompiled once.  The folder lies under
``$NUMBA_CACHE_DIR`` when that is set, else in the package's ``__pycache__`` (or
``~/.cache/shepherd2d`` when the package folder is read-only).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path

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


WARM_MARKER = "warm"
"""The file ``python -m shepherd2d warmup`` leaves in :data:`CACHE_DIR` once every kernel
is compiled there."""


def cache_state() -> str:
    """``"warm"`` (every kernel compiled: the warm-up's marker is there), ``"partial"``
    (some kernels are cached) or ``"empty"``; ``"off"`` under ``NUMBA_DISABLE_JIT=1``."""
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return "off"
    folder = Path(CACHE_DIR)
    if (folder / WARM_MARKER).exists():
        return "warm"
    try:
        cached = next(folder.rglob("*.nbi"), None) is not None
    except OSError:
        cached = False
    return "partial" if cached else "empty"
