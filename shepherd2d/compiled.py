"""One decorator for every compiled kernel, with a cache that cannot go stale.

The kernels cache into :data:`._cache.CACHE_DIR`, a folder keyed by the sources of every
kernel module (:mod:`._cache` says why); numba's global setting is changed only while a
kernel of ours is being decorated.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba
from numba import cfunc as _numba_cfunc
from numba import njit

from ._cache import CACHE_DIR, KERNEL_MODULES, cache_dir, sources_key
from .firstrun import follow_tree

follow_tree()  # a worker of a command that found the cache cold says so if it compiles first

__all__ = ["CACHE_DIR", "KERNEL_MODULES", "cache_dir", "cfunc", "jit", "sources_key"]

F = TypeVar("F", bound=Callable[..., Any])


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
