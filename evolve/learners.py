"""``python -m evolve.learners``: the learner ladder (every selector on the same seeds).

The command is :mod:`evolve.cli.learners` (console script ``evolve-learners``).
"""

if __name__ == "__main__":  # guarded: "spawn" workers import this module as __mp_main__
    from .cli.learners import main

    raise SystemExit(main())
