"""Train PPO (stable-baselines3) on the batched vector env: the package's trainer.

    pip install -e ".[rl]"
    python examples/train_ppo.py --steps 200000 --out runs/ppo

is ``python -m evolve.ppo`` (console script ``evolve-ppo``; see docs/evolve.md, "PPO"):
the training, its curve, the held-out evaluation and the actor file (``--policy
sb3:PATH``) live in :mod:`evolve.core.ppo`.  This file only forwards its arguments.
"""

from __future__ import annotations

import sys

from evolve.cli.ppo import main

if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
