"""A first run that speaks: one line on stderr before a command compiles the simulator's
kernels, which takes about :data:`COLD_SECONDS` on an empty cache and never again.

Imported by the command lines (``shepherd2d.cli``, ``evolve.cli``) before their heavy
imports, so the line comes within a second or two of the start.  It reads only the cache
folder (:mod:`._cache`), no numba.  ``make setup`` runs ``python -m shepherd2d warmup``,
which compiles every kernel ahead and leaves the folder warm.
"""

from __future__ import annotations

import os
import sys
from typing import TextIO

from ._cache import CACHE_DIR, cache_state

COLD_SECONDS = 80
"""About how long ``python -m shepherd2d warmup`` takes on an empty cache: measured with
``NUMBA_CACHE_DIR=$(mktemp -d) python -m shepherd2d warmup`` on the project's 2-core x86_64
machine (docs/install.md has the figure, its date and the load)."""
WARMUP_COMMAND = "python -m shepherd2d warmup"
_QUIET = "SHEPHERD2D_FIRST_RUN_SAID"
"""Set once the line was written, so that the process's own workers stay quiet."""


def announce(stream: TextIO | None = None) -> str:
    """Write the first-run line to ``stream`` (stderr) when kernels are still to compile,
    once per process tree; the cache's state (:func:`._cache.cache_state`)."""
    state = cache_state()
    if state in ("warm", "off") or os.environ.get(_QUIET):
        return state
    out = sys.stderr if stream is None else stream
    if state == "empty":
        line = (
            f"compiling the simulator's kernels once for this machine, about {COLD_SECONDS} s "
            f"(cached in {CACHE_DIR}; `{WARMUP_COMMAND}` does it ahead)"
        )
    else:
        line = (
            "compiling the simulator's kernels not cached yet (up to about "
            f"{COLD_SECONDS} s, once; `{WARMUP_COMMAND}` compiles them all ahead)"
        )
    try:
        out.write(line + "\n")
        out.flush()
    except (OSError, ValueError):  # no usable stderr: nothing to say it on
        pass
    os.environ[_QUIET] = "1"
    return state
