"""``evolve-ppo`` (``python -m evolve.ppo``): train PPO on the batched vector env.

The training is :mod:`evolve.core.ppo`; this module is its command line: one option per
:class:`~evolve.core.ppo.PPOConfig` field (flag = field name with dashes, help = its
docstring), ``--out DIR`` for the files (``ppo-noise-X.pt`` the actor, ``.csv`` the
training curve, ``.json`` the metrics), ``--bench`` to measure the speed instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from shepherd2d.cli.common import OneLineParser

from ..core.ppo import PPOConfig, baseline_returns, format_baselines, format_report, train
from .common import HelpFormatter, add_field_options, command_main, option_flags, prepare_out

OPTIONS = [(PPOConfig, f.name) for f in dataclasses.fields(PPOConfig)]


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evolve-ppo`` (``python -m evolve.ppo``)."""
    parser = OneLineParser(
        prog="evolve-ppo",
        description="Train PPO (stable-baselines3, the rl extra) on the batched vector env, "
        "evaluate the saved actor on the held-out seeds beside Strombom, and write the actor "
        "(tensors + JSON, run it with --policy sb3:PATH), its training curve and metrics "
        "(also `python -m evolve.ppo`).",
        formatter_class=HelpFormatter,
    )
    add_field_options(parser.add_argument_group("training"), OPTIONS)
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for ppo-noise-X.pt, .csv and .json (default: write nothing)",
    )
    parser.add_argument(
        "--bench",
        action="store_true",
        help="measure: the vector env alone, then training at these settings (no held-out "
        "evaluation); prints both rates",
    )
    parser.add_argument(
        "--baselines",
        action="store_true",
        help="instead of training: the env's reward for strombom, collect, drive and rest "
        "at these env settings (20 episodes; the diagnosis in docs/envs.md)",
    )
    parser.add_argument("--json", action="store_true", help="print the whole report as JSON")
    return parser


def run_command(args: argparse.Namespace) -> int:
    """The training the options describe; the exit status."""
    config = PPOConfig(**{name: getattr(args, name) for _, name in OPTIONS})
    if args.baselines:
        rows = baseline_returns(config)
        print(
            json.dumps(rows, indent=1, allow_nan=False)
            if args.json
            else format_baselines(rows, config)
        )
        return 0
    if args.out is not None:
        prepare_out(args.out)

    def progress(row: dict) -> None:
        sys.stderr.write(
            f"\r{row['env_steps']} env-steps, {row['episodes']} episodes, "
            f"success {row['success_rate'] or 0:.2f}   "
        )

    report = train(config, args.out, on_row=None if args.json else progress, bench=args.bench)
    if not args.json:
        sys.stderr.write("\n")
    print(json.dumps(report, indent=1, allow_nan=False) if args.json else format_report(report))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evolve-ppo`` with ``argv``; the exit status."""
    return command_main(argv, build_parser(), run_command, flags=option_flags(OPTIONS))
