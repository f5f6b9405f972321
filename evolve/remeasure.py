"""``python -m evolve.remeasure``: the shipped policies on seeds no study used.

For every ``noise-*.pt`` in ``--dir`` (default ``policies/trained``), runs it at its own
noise level on ``--episodes`` seeds from ``--seed`` (default 5e9, used by nothing else)
and prints its recorded held-out success beside the new figure, with the z of the
difference (two binomial proportions).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Sequence
from pathlib import Path

REMEASURE_BASE = 5_000_000_000
"""First seed of the re-measurement (training < 1e9, held-out 1e9 + i, validation 2e9 + i,
the calibrated reading's gain 3e9 + i)."""


def main(argv: Sequence[str] | None = None) -> int:
    from policies import PolicyError
    from policies.policy_file import load_policy, trained_dir
    from shepherd2d.metrics import summarise
    from shepherd2d.runner import run_episodes
    from shepherd2d.scenario import load_scenario

    p = argparse.ArgumentParser(
        prog="python -m evolve.remeasure", description=__doc__.splitlines()[0]
    )
    p.add_argument("--dir", type=Path, default=None, help="folder of noise-*.pt files")
    p.add_argument("--seed", type=int, default=REMEASURE_BASE, help="first seed")
    p.add_argument("--episodes", type=int, default=100, help="episodes per policy")
    args = p.parse_args(argv)
    folder = args.dir if args.dir is not None else trained_dir()
    files = sorted(folder.glob("noise-*.pt"), key=lambda f: float(f.stem.split("-")[1]))
    if not files or args.episodes < 1 or args.seed < 0:
        sys.stderr.write(f"error: {folder}: no noise-*.pt files, or a bad --episodes/--seed\n")
        return 2
    worst = 0.0
    for path in files:
        try:
            policy = load_policy(path)
        except PolicyError as exc:
            sys.stderr.write(f"error: {exc}\n")
            return 2
        meta = policy.metadata
        recorded = meta["sweep"]["heldout_success_rate"]
        sc = meta["scenario"]
        base = load_scenario(sc["name"])
        scenario = base.replace(
            n_sheep=sc["n_sheep"],
            max_steps=sc["max_steps"],
            actuation_noise=sc["actuation_noise"],
            perception_noise=sc["perception_noise"],
            model=dataclasses.replace(base.model, noise_model=sc["model"]["noise_model"]),
        )
        seeds = list(range(args.seed, args.seed + args.episodes))
        got = summarise(run_episodes(scenario, policy, seeds)[0])["success_rate"]
        se = math.sqrt((recorded * (1 - recorded) + got * (1 - got)) / args.episodes)
        z = (got - recorded) / se if se > 0 else 0.0
        worst = max(worst, abs(z))
        print(
            f"{path.name}: recorded held-out {recorded:.0%}, on {args.episodes} new seeds "
            f"{got:.0%} (z = {z:+.2f})",
            flush=True,
        )
    print(f"largest |z| {worst:.2f} over {len(files)} policies")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
