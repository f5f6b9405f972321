"""One decorator for every compiled kernel, with a cache that cannot go stale.

The kernels cache into :data:`._cache.CACHE_DIR`, a folder keyed by the sources of every
kernel module (:mod:`._cache` says why); numba's global setting is changed only while a
kernel of ours is being decorated.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any, TypeVar

import numba
from numba import cfunc as _numba_cfunc
from numba import njit
from numba.core import event as _numba_event

from ._cache import CACHE_DIR, KERNEL_MODULES, cache_dir, sources_key
from .firstrun import follow_tree

follow_tree()  # a worker of a command that found the cache cold says so if it compiles first


class _SignalsHeldWhileCompiling(_numba_event.Listener):
    """Hold Ctrl-C and SIGTERM (each while it has a Python handler) as long as numba holds
    its compiler lock, and deliver them the moment the lock is released.

    Compiling a kernel, and loading one from the cache, runs Python inside LLVM's C
    callbacks; a ``KeyboardInterrupt`` raised there is printed as "Exception ignored" and
    dropped, and the command runs on as if never interrupted.  Held, the signal arrives in
    ordinary Python a kernel later (a kernel compiles in seconds, loads in milliseconds).
    Only the main thread, where Python runs signal handlers, is concerned.
    """

    def __init__(self) -> None:
        self._depth = 0
        self._previous: dict[int, Any] = {}
        self._pending: list[int] = []

    def _hold(self, signum: int, _frame: FrameType | None) -> None:
        self._pending.append(signum)

    def on_start(self, event: _numba_event.Event) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        self._depth += 1
        if self._depth > 1:  # the lock is re-entrant: hold from the outermost acquire
            return
        for signum in (signal.SIGINT, signal.SIGTERM):
            handler = signal.getsignal(signum)
            if callable(handler):
                self._previous[signum] = signal.signal(signum, self._hold)

    def on_end(self, event: _numba_event.Event) -> None:
        if threading.current_thread() is not threading.main_thread() or self._depth == 0:
            return
        self._depth -= 1
        if self._depth:
            return
        previous, self._previous = self._previous, {}
        pending, self._pending = self._pending, []
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(pending):
            signal.raise_signal(signum)  # handled by the restored handler, outside numba


_numba_event.register("numba:compiler_lock", _SignalsHeldWhileCompiling())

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
