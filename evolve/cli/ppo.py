"""``evolve-ppo`` (``python -m evolve.ppo``): train PPO on the batched vector env.

The training is :mod:`evolve.core.ppo`; this module is its command line: one option per
:class:`~evolve.core.ppo.PPOConfig` field (flag = field name with dashes, help = its
docstring, with its range), ``--out DIR`` for the files (``ppo-noise-X.pt`` the actor,
``.csv`` the training curve, ``.json`` the metrics, written last: a folder without it holds
an unfinished run; ``ppo-ACTION-noise-X`` for ``--action parametric|velocity``), by default
``runs/ppo-[ACTION-][READING-]noise-X-seed-S``; ``--bench`` measures
the speed instead (and keeps nothing without ``--out``).  The folder is claimed for the
run's life, and one that holds a run is refused without ``--overwrite``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from shepherd2d.cli.common import OneLineParser, UsageError

from ..core.ppo import PPOConfig, baseline_returns, format_baselines, format_report, train
from .common import (
    OUT_RULE,
    HelpFormatter,
    add_field_options,
    claimed_out,
    command_main,
    option_flags,
    stderr_is_terminal,
)

OPTIONS = [(PPOConfig, f.name) for f in dataclasses.fields(PPOConfig)]
FLAGS = option_flags(OPTIONS)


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
        help="folder for ppo-[ACTION-][READING-]noise-X.pt (the actor), .csv (the training "
        "curve) and .json (the metrics, written last) (default: "
        "runs/ppo-[ACTION-][READING-]noise-X-seed-S; with --bench nothing is kept); "
        f"{OUT_RULE}",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a run already in --out (its three files are deleted first)",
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
        "at these env settings (20 episodes, action select; the diagnosis in docs/envs.md)",
    )
    parser.add_argument("--json", action="store_true", help="print the whole report as JSON")
    return parser


BASELINE_FIELDS = ("noise", "noise_model", "max_steps", "reward", "observation",
                   "decision_interval", "seed", "gamma")  # fmt: skip
"""The settings ``--baselines`` reads (the env's and the discount); the others train."""


def default_out(config: PPOConfig) -> Path:
    """``runs/ppo-[ACTION-][READING-]noise-X-seed-S``: the folder without ``--out``."""
    return Path("runs") / f"{config.stem()}-seed-{config.seed}"


def _unused(config: PPOConfig, names: Sequence[str], because: str) -> None:
    """:class:`UsageError` for the first of ``names`` given a value other than its default
    (it would be silently ignored ``because``)."""
    defaults = PPOConfig()
    for name in names:
        if getattr(config, name) != getattr(defaults, name):
            raise UsageError(f"{FLAGS[name]}: not used {because}; drop it")


def run_command(args: argparse.Namespace) -> int:
    """The training the options describe; the exit status."""
    config = PPOConfig(**{name: getattr(args, name) for _, name in OPTIONS})
    if args.baselines:
        for flag, given in (("--bench", args.bench), ("--out", args.out is not None),
                            ("--overwrite", args.overwrite)):  # fmt: skip
            if given:
                raise UsageError(f"--baselines and {flag}: --baselines trains nothing and "
                                 "writes nothing; choose one")  # fmt: skip
        _unused(config, [n for _, n in OPTIONS if n not in BASELINE_FIELDS], "by --baselines")
        rows = baseline_returns(config)
        print(
            json.dumps(rows, indent=1, allow_nan=False)
            if args.json
            else format_baselines(rows, config)
        )
        return 0
    if args.bench:
        _unused(config, ["heldout"], "by --bench (it evaluates nothing)")
    if args.bench and args.out is None:
        if args.overwrite:
            raise UsageError("--overwrite: --bench without --out keeps nothing to overwrite")
        sys.stderr.write("evolve-ppo --bench: measuring only, nothing is kept (give --out "
                         "DIR to keep the actor, curve and metrics)\n")  # fmt: skip
        return _train(args, config, None)
    out = args.out if args.out is not None else default_out(config)
    # the files of this stem only: runs of other noise levels may share the folder
    with claimed_out(out, default=args.out is None, prog="evolve-ppo", part=config.stem()):
        stem = config.stem()
        names = [f"{stem}.{ext}" for ext in ("pt", "csv", "json")]
        found = [n for n in names if (out / n).exists() or (out / n).is_symlink()]
        if found and not args.overwrite:
            what = "a run" if names[2] in found else "an unfinished run (no metrics)"
            raise UsageError(
                f"--out {out}: already holds {what} ({found[0]}); replace it with "
                "--overwrite, or choose another --out"
            )
        for name in found:  # --overwrite: none of the old run's files may stay beside the new
            try:
                (out / name).unlink()
            except OSError as exc:
                raise UsageError(
                    f"--overwrite: cannot remove {out / name} ({exc.strerror or exc})"
                ) from None
        return _train(args, config, out)


def _train(args: argparse.Namespace, config: PPOConfig, out: Path | None) -> int:
    terminal = stderr_is_terminal()

    def progress(row: dict) -> None:
        line = (
            f"{row['env_steps']} env-steps, {row['episodes']} episodes, "
            f"success {row['success_rate'] or 0:.2f}"
        )
        # a bar on a terminal only; a log gets a plain line per rollout
        sys.stderr.write(f"\r{line}   " if terminal else f"{line}\n")
        sys.stderr.flush()

    try:
        report = train(config, out, on_row=None if args.json else progress, bench=args.bench)
    finally:
        if terminal and not args.json:
            sys.stderr.write("\n")
    print(json.dumps(report, indent=1, allow_nan=False) if args.json else format_report(report))
    if out is not None and not args.json:
        print(f"wrote {out}/: {', '.join(report['files'].values())}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evolve-ppo`` with ``argv``; the exit status."""
    return command_main(
        argv,
        build_parser(),
        run_command,
        flags=FLAGS,
        hint="; the files so far are kept without their metrics .json (train again with "
        "--overwrite)",
    )
