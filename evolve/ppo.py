"""``python -m evolve.ppo``: train PPO on the batched vector env.

The command is :mod:`evolve.cli.ppo` (console script ``evolve-ppo``).
"""

if __name__ == "__main__":  # guarded: "spawn" workers import this module as __mp_main__
    from .cli.ppo import main

    raise SystemExit(main())
