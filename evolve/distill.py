"""``python -m evolve.distill``: the learned dog, by imitation of the lookahead oracle.

The command is :mod:`evolve.cli.distill` (console script ``evolve-distill``).
"""

if __name__ == "__main__":  # guarded: "spawn" workers import this module as __mp_main__
    from .cli.distill import main

    raise SystemExit(main())
