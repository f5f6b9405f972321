"""``python -m evolve.obstacle_report``: the obstacle study's table and figure.

The command is :mod:`evolve.cli.obstacle_report` (console script ``evolve-obstacles``).
"""

if __name__ == "__main__":  # guarded: "spawn" workers import this module as __mp_main__
    from .cli.obstacle_report import main

    raise SystemExit(main())
