"""``python -m evolve.bench``: the speed of evolution.

The command is :mod:`evolve.cli.bench` (console script ``evolve-bench``).
"""

if __name__ == "__main__":  # guarded: "spawn" workers import this module as __mp_main__
    from .cli.bench import main

    raise SystemExit(main())
