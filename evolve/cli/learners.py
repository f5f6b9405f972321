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
    check_budget,
    episode_count,
    policy_load,
    scenario_from_args,
    scenario_values,
    seed_value,
)
from shepherd2d.params import NOISE_MODELS
from shepherd2d.scenario import body_steps

from ..core.backends import check_backend
from ..core.problem import HELDOUT_BASE
from ..study.jobs import JobStoreError
from ..study.learners import LadderError, cell_policy, cell_scenario, parse_learner, run_ladder
from .common import BACKEND_FLAGS, HelpFormatter, add_backend_options, claimed_out, command_main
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


def ladder_job_files(out: Path) -> list[Path]:
    """The cells a ladder filed in ``out/jobs/<learner>/`` (finished or not)."""
    return sorted((out / "jobs").glob("*/*.json"))


def remove_ladder_files(out: Path) -> None:
    """``--overwrite``: delete what a ladder writes (its three files and every filed cell,
    of any rung), after every check has passed; other files stay."""
    for path in [*(out / f for f in LADDER_FILES), *ladder_job_files(out)]:
        if path.is_file() or path.is_symlink():
            try:
                path.unlink()
            except OSError as exc:
                raise UsageError(
                    f"--overwrite: cannot remove {path} ({exc.strerror or exc})"
                ) from None
    for folder in [*sorted((out / "jobs").glob("*")), out / "jobs"]:
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()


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
    # --noise and --noise-model: the ladder sets them per cell, so they are not shown, and
    # refused at run time with the reason
    add_scenario_args(p, hidden={"--noise", "--noise-model"})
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
    cells, work = 0, 0.0
    for learner in learners:  # every file is read once before anything runs
        if learner.policy == "bound":
            continue
        for reading in readings:
            for noise in noises:
                scenario = cell_scenario(base, noise=noise, reading=reading)
                for run in range(learner.runs):
                    name = learner.policy_name(noise=noise, reading=reading, run=run)
                    policy = cell_policy(
                        name, noise, run, template=learner.policy, scenario=scenario,
                        reading=reading,
                    )  # fmt: skip
                    cells += 1
                    work += body_steps(
                        args.episodes, scenario.max_steps, scenario.n_sheep, scenario.n_dogs
                    ) * policy_load(name, policy, args.episodes, scenario)
    check_budget(  # each cell's episodes are one batch; every cell counted at its budget
        (args.episodes, base),
        round(work),
        batch_flags=f"--episodes {args.episodes}",
        work_flags=f"--episodes {args.episodes} in {cells} cells (--learner runs x "
        f"--readings x --noise-levels, the oracle's branches counted) {scenario_values(base)}",
    )
    with claimed_out(args.out, prog="evolve-learners"):  # no other ladder writes here now
        held = [f for f in LADDER_FILES if (args.out / f).exists()] + [
            str(p.relative_to(args.out)) for p in ladder_job_files(args.out)
        ]
        if held and not (args.resume or args.overwrite):
            what = "a ladder" if held[0] in LADDER_FILES else "an unfinished ladder's cells"
            raise UsageError(
                f"--out {args.out}: holds {what} ({held[0]}); continue it with --resume, "
                "redo it with --overwrite, or choose another --out"
            )
        if args.overwrite:
            remove_ladder_files(args.out)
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
