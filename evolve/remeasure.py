"""``python -m evolve.remeasure``: the shipped policies on seeds no study used.

The command is :mod:`evolve.cli.remeasure` (console script ``evolve-remeasure``).
"""

if __name__ == "__main__":  # guarded: "spawn" workers import this module as __mp_main__
    from .cli.remeasure import main

    raise SystemExit(main())
