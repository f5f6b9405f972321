"""``python -m evolve.sensitivity``: the claims' verdicts of finished sweeps.

The command is :mod:`evolve.cli.sensitivity` (console script ``evolve-sensitivity``).
"""

if __name__ == "__main__":  # guarded: "spawn" workers import this module as __mp_main__
    from .cli.sensitivity import main

    raise SystemExit(main())
