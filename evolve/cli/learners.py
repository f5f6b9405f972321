"""``evolve-learners`` (``python -m evolve.learners``): the learner ladder.

Every learner (:mod:`evolve.study.learners`) on the same held-out seeds at every noise
level and reading; writes ``learners.csv``, ``learners.json`` (settings and this
command) and ``learners.png``.  The output folder follows the rule of every command (at
most its last folder is created); a folder that already holds a ladder needs
``--resume`` (run only the missing cells; a cell filed with other settings is refused)
or ``--overwrite`` (run every cell again).  Bad input: one line, exit 2.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from shepherd2d.cli.common import (
    OneLineParser,
    UsageError,
    add_scenario_args,
    episode_count,
    scenario_from_args,
    seed_value,
)
from shepherd2d.params import NOISE_MODELS

from ..core.backends import check_backend
from ..core.problem import HELDOUT_BASE
from ..study.jobs import JobStoreError
from ..study.learners import LadderError, cell_policy, parse_learner, run_ladder
from .common import BACKEND_FLAGS, HelpFormatter, add_backend_options, command_main, prepare_out
from .sweep import parse_levels

DEFAULT_LEARNERS = (
    "strombom=strombom",
    "cadsheep=cadsheep",
    "ga=nn:{noise}",
    "ppo=sb3:ppo-noise-{noise}.pt",
    "lookahead=lookahead",
    "bound=bound",
)
"""The shipped rungs: the two heuristics, the shipped GA networks (the project's
protocol, one run per level), the shipped PPO actors (noise 0, 0.5, 1.0), the oracle and
the kinematic bound."""
LADDER_FILES = ("learners.csv", "learners.json", "learners.png")


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evolve-learners`` (``python -m evolve.learners``)."""
    p = OneLineParser(
        prog="evolve-learners",
        description="The learner ladder: every selector on the same held-out seeds "
        "(also `python -m evolve.learners`).",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("runs/learners"), help="output folder")
    p.add_argument(
        "--learner",
        action="append",
        default=None,
        metavar="NAME=POLICY[@RUNS]",
        help="a rung (repeat; replaces the defaults): a policy name with {noise}, "
        "{reading}, {run} filled per cell, or 'bound' (default: "
        + ", ".join(DEFAULT_LEARNERS)
        + ")",
    )
    p.add_argument(
        "--noise-levels", default="0,0.5,1.0", help="actuation noise levels (comma list)"
    )
    p.add_argument(
        "--readings",
        default="displacement,heading",
        help=f"noise readings (comma list of {', '.join(NOISE_MODELS)})",
    )
    p.add_argument("--episodes", type=episode_count, default=100, help="seeds per cell")
    p.add_argument(
        "--seed",
        type=seed_value,
        default=HELDOUT_BASE,
        help="first seed (default: the project's held-out seeds)",
    )
    p.add_argument("--resume", action="store_true", help="run only the cells not yet filed")
    p.add_argument("--overwrite", action="store_true", help="run every cell again")
    p.add_argument("--no-figure", action="store_true", help="skip learners.png")
    add_backend_options(p.add_argument_group("backend"))
    add_scenario_args(p)  # --noise is refused at run time: the ladder sets it per cell
    return p


def run_command(args: argparse.Namespace) -> int:
    """Everything is checked before any cell runs; the exit status."""
    for flag, dest in (("--noise", "noise"), ("--noise-model", "noise_model")):
        if getattr(args, dest, None) is not None:
            raise UsageError(
                f"{flag}: the ladder sets it per cell (use --noise-levels, --readings)"
            )
    learners = [parse_learner(t) for t in (args.learner or DEFAULT_LEARNERS)]
    names = [x.name for x in learners]
    if len(set(names)) != len(names):
        raise UsageError(
            f"--learner: the name {next(n for n in names if names.count(n) > 1)!r} is twice"
        )
    noises = parse_levels(args.noise_levels)
    readings = [r.strip() for r in args.readings.split(",")]
    for reading in readings:
        if reading not in NOISE_MODELS:
            raise UsageError(f"--readings: {reading!r} is not one of {', '.join(NOISE_MODELS)}")
    if len(set(readings)) != len(readings):
        raise UsageError("--readings: a reading is given twice")
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite: choose one")
    check_backend(args.workers, args.ray)
    base = scenario_from_args(args)
    seeds = list(range(args.seed, args.seed + args.episodes))
    for learner in learners:  # every file is read once before anything runs
        if learner.policy == "bound":
            continue
        for reading in readings:
            for noise in noises:
                for run in range(learner.runs):
                    name = learner.policy_name(noise=noise, reading=reading, run=run)
                    cell_policy(name, noise, run)
    held = [args.out / f for f in LADDER_FILES if (args.out / f).exists()]
    if held and not (args.resume or args.overwrite):
        raise UsageError(
            f"--out {args.out}: holds a ladder ({held[0].name}); use --resume or --overwrite"
        )
    prepare_out(args.out)
    outcome = run_ladder(
        learners,
        base=base,
        noises=noises,
        readings=readings,
        seeds=seeds,
        out=args.out,
        command=shlex.join(["python", "-m", "evolve.learners", *sys.argv[1:]]),
        workers=args.workers,
        ray=args.ray,
        resume=args.resume,
        figure=not args.no_figure,
    )
    for row in outcome.rows:
        print(
            f"{row['learner']:>10} {row['reading']:>12} noise {row['noise']:<4} "
            f"success {row['success']:6.1%}  median steps {row['median_steps']:7.1f}  "
            f"efficiency {row['efficiency']:.3f} [{row['efficiency_lo']:.3f}, "
            f"{row['efficiency_hi']:.3f}]"
        )
    print(
        f"wrote {args.out}/: {', '.join(LADDER_FILES[: 2 if args.no_figure else 3])} "
        f"({outcome.ran} cells run, {outcome.skipped} resumed)"
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evolve-learners`` with ``argv``; the exit status."""
    return command_main(
        argv,
        build_parser(),
        run_command,
        flags=BACKEND_FLAGS,
        errors=(LadderError, JobStoreError),
    )
