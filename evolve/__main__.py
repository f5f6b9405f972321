"""``python -m evolve``: one GA run.

The command is :mod:`evolve.cli.evolve` (console script ``evolve``).
"""

if __name__ == "__main__":  # guarded: "spawn" workers import this module as __mp_main__
    from .cli.evolve import main

    raise SystemExit(main())
