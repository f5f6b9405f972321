"""``python -m evolve``: see :mod:`evolve.cli`."""

from __future__ import annotations

if __name__ == "__main__":  # guarded: "spawn" workers import this module as __mp_main__
    from .cli import main

    raise SystemExit(main())
