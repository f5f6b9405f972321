"""``python -m evolve.sweep``: the paper's experiments in one command.

The command is :mod:`evolve.cli.sweep` (console script ``evolve-sweep``).
"""

if __name__ == "__main__":  # guarded: "spawn" workers import this module as __mp_main__
    from .cli.sweep import main

    raise SystemExit(main())
