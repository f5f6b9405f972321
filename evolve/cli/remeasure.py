"""``evolve-remeasure`` (``python -m evolve.remeasure``): the shipped policies on seeds no
study used.

For every ``noise-*.pt`` in ``--dir`` (default ``policies/trained``), runs it at its own
noise level on ``--episodes`` seeds from ``--seed`` (default 5e9, used by nothing else)
and prints its recorded held-out success beside the new figure, with the z of the
difference (two binomial proportions; :mod:`evolve.study.remeasure`).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from shepherd2d.cli.common import OneLineParser, UsageError, episode_count, seed_value

from ..study.remeasure import (
    REMEASURE_BASE,
    RemeasureError,
    policy_files,
    recorded_scenario,
    recorded_success,
    remeasure,
)
from .common import HelpFormatter, command_main


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evolve-remeasure`` (``python -m evolve.remeasure``)."""
    p = OneLineParser(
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
    p.add_argument(
        "--seed", type=seed_value, default=REMEASURE_BASE, help="first seed, a whole number >= 0"
    )
    p.add_argument("--episodes", type=episode_count, default=100, help="episodes per policy")
    return p


def run_command(args: argparse.Namespace) -> int:
    """Every policy file is read and checked before any episode runs; the exit status."""
    from policies.policy_file import load_policy, trained_dir

    folder = args.dir if args.dir is not None else Path(str(trained_dir()))
    if not folder.is_dir():
        raise UsageError(f"--dir {folder}: not a folder")
    files = policy_files(folder)
    if not files:
        raise UsageError(f"--dir {folder}: no noise-*.pt files")
    policies = []
    for path in files:  # a bad file is refused before anything runs
        policy = load_policy(path)
        recorded_success(policy, str(path))
        recorded_scenario(policy, str(path))
        policies.append(policy)
    worst = 0.0
    for path, policy in zip(files, policies, strict=True):
        result = remeasure(policy, seed=args.seed, episodes=args.episodes, where=str(path))
        worst = max(worst, abs(result.z))
        print(
            f"{path.name}: recorded held-out {result.recorded:.0%}, on {args.episodes} new "
            f"seeds {result.measured:.0%} (z = {result.z:+.2f})",
            flush=True,
        )
    print(f"largest |z| {worst:.2f} over {len(files)} policies")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evolve-remeasure`` with ``argv`` (default: the process's arguments); the exit
    status."""
    return command_main(argv, build_parser(), run_command, flags={}, errors=(RemeasureError,))
