"""``evolve-remeasure`` (``python -m evolve.remeasure``): the shipped policies on seeds no
study used.

For every ``noise-*.pt`` in ``--dir`` (default ``policies/trained``), runs it at its own
noise level on ``--episodes`` seeds from ``--seed`` (default 5e9, used by nothing else)
and prints its recorded held-out success beside the new figure, with the z of the
difference (two binomial proportions; :mod:`evolve.study.remeasure`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from shepherd2d.cli.common import EXIT_USAGE

from ..study.remeasure import REMEASURE_BASE, policy_files, remeasure
from .common import HelpFormatter, parse_args


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evolve-remeasure`` (``python -m evolve.remeasure``)."""
    p = argparse.ArgumentParser(
        prog="evolve-remeasure",
        description="The shipped policies on seeds no study used "
        "(also `python -m evolve.remeasure`).",
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "--dir",
        type=Path,
        default=None,
        help="folder of noise-*.pt files (default: the shipped policies/trained)",
    )
    p.add_argument("--seed", type=int, default=REMEASURE_BASE, help="first seed")
    p.add_argument("--episodes", type=int, default=100, help="episodes per policy")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evolve-remeasure`` with ``argv`` (default: the process's arguments); the exit
    status."""
    from policies import PolicyError
    from policies.policy_file import load_policy, trained_dir

    args = parse_args(build_parser(), argv)
    if isinstance(args, int):
        return args
    folder = args.dir if args.dir is not None else trained_dir()
    files = policy_files(folder)
    if not files or args.episodes < 1 or args.seed < 0:
        sys.stderr.write(f"error: {folder}: no noise-*.pt files, or a bad --episodes/--seed\n")
        return EXIT_USAGE
    worst = 0.0
    for path in files:
        try:
            policy = load_policy(path)
        except PolicyError as exc:
            sys.stderr.write(f"error: {exc}\n")
            return EXIT_USAGE
        result = remeasure(policy, seed=args.seed, episodes=args.episodes)
        worst = max(worst, abs(result.z))
        print(
            f"{path.name}: recorded held-out {result.recorded:.0%}, on {args.episodes} new "
            f"seeds {result.measured:.0%} (z = {result.z:+.2f})",
            flush=True,
        )
    print(f"largest |z| {worst:.2f} over {len(files)} policies")
    return 0
