"""A first run that speaks: one line on stderr when a command starts compiling the
simulator's kernels, which takes about :data:`COLD_SECONDS` on an empty cache and never again.

Imported by the command lines (``shepherd2d.cli``, ``evolve.cli``) before their heavy
imports.  On a warm cache it does nothing.  On a cold one it asks numba to tell it when a
kernel starts compiling (numba's ``numba:compile`` event, which loading a cached kernel
does not raise) and writes the line then: a command refused for a bad argument before
it compiles anything still says one line, its refusal.  The line is said once per
process tree: the workers a command spawns inherit a token, and whichever process
compiles first claims it.  ``make setup`` runs ``python -m shepherd2d warmup``, which
compiles every kernel ahead and leaves the cache warm.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import sys
import tempfile
from typing import TextIO

from ._cache import CACHE_DIR, cache_state

COLD_SECONDS = 80
"""About how long ``python -m shepherd2d warmup`` takes on an empty cache: measured with
``NUMBA_CACHE_DIR=$(mktemp -d) python -m shepherd2d warmup`` on the project's 2-core x86_64
machine (docs/install.md has the figure, its date and the load)."""
WARMUP_COMMAND = "python -m shepherd2d warmup"
_TREE = "SHEPHERD2D_FIRST_RUN_TREE"
"""The process tree's token: the name of the file whose creation claims the line."""
_STATE = "SHEPHERD2D_FIRST_RUN_STATE"
"""The cache's state when the tree's command started (its workers may find it half filled)."""
_listening = False


def first_run_line(state: str) -> str:
    """What a process about to compile says, for a cache ``"empty"`` or ``"partial"``."""
    if state == "empty":
        return (
            f"compiling the simulator's kernels once for this machine, about {COLD_SECONDS} s "
            f"(cached in {CACHE_DIR}; `{WARMUP_COMMAND}` does it ahead)"
        )
    return (
        "compiling the simulator's kernels not cached yet (up to about "
        f"{COLD_SECONDS} s, once; `{WARMUP_COMMAND}` compiles them all ahead)"
    )


def _claim(token: str) -> bool:
    """Whether this process is the first of its tree to speak (an exclusive create)."""
    try:
        os.close(os.open(token, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
    except FileExistsError:
        return False
    except OSError:  # no writable temporary folder: speak rather than stay silent
        return True
    return True


def announce(stream: TextIO | None = None) -> str:
    """Arrange for the first-run line to be written to ``stream`` (stderr) when this
    process or one of its workers starts compiling a kernel; the cache's state
    (:func:`._cache.cache_state`).  Nothing is written, nor numba imported, on a warm
    cache or without numba's JIT."""
    state = cache_state()
    if state in ("warm", "off"):
        return state
    token = os.environ.get(_TREE)
    if token is None:  # the tree's first process: make the token, remove it at the end
        token = os.path.join(tempfile.gettempdir(), f"shepherd2d-first-run-{os.getpid()}")
        with contextlib.suppress(OSError):
            os.unlink(token)  # a file left by a killed process of a reused pid
        os.environ[_TREE] = token
        os.environ[_STATE] = state
        atexit.register(_forget, token)
    if not _listening:  # a second command line in one process listens once
        _listen(token, first_run_line(os.environ.get(_STATE, state)), stream)
    return state


def follow_tree() -> None:
    """In a process of a tree whose command announced a cold cache (a pool's or a
    sweep's worker inherits its token), listen for this process's first compile too:
    whichever process of the tree compiles first says the line.  Called when the
    kernels' decorator module is imported (:mod:`.compiled`)."""
    token = os.environ.get(_TREE)
    if token is None or _listening:
        return
    if cache_state() not in ("warm", "off"):
        _listen(token, first_run_line(os.environ.get(_STATE, "partial")), None)


def _forget(token: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(token)


def _listen(token: str, line: str, stream: TextIO | None) -> None:
    global _listening
    from numba.core import event

    _listening = True

    class FirstCompile(event.Listener):
        heard = False

        def on_start(self, ev: event.Event) -> None:
            if self.heard:  # numba broadcasts every compile; only the first one speaks
                return
            self.heard = True
            if not _claim(token):
                return
            out = sys.stderr if stream is None else stream
            try:
                out.write(line + "\n")
                out.flush()
            except (OSError, ValueError):  # no usable stderr: nothing to say it on
                pass

        def on_end(self, ev: event.Event) -> None:
            pass

    event.register("numba:compile", FirstCompile())
