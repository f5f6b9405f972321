"""``evolve`` (``python -m evolve``): evolve a drive/collect/rest selector (Algorithm 1).

Example: ``python -m evolve --noise 0.6`` (20 x 20 generations, 10 episodes per
evaluation, all cores) writes ``runs/noise-0.6-seed-0/``.  Bad input (impossible option,
unwritable folder, corrupt checkpoint, ``--resume`` without a checkpoint) prints one line
on stderr and exits with status 2 without touching files already written.

Output folders: a command creates at most the last component of an output path;
everything above it must exist and be writable.  (The default folder, ``runs/NAME``, also
creates ``runs/`` in the current folder.)

Ctrl-C (SIGINT) or SIGTERM stop the run after the last finished generation: the
checkpoint stays intact, one line says how to continue (the same command with
``--resume``), and the exit status is 130 (Ctrl-C) or 143 (SIGTERM).  A generation
counts as finished once its files are on disk (its validation included): the stop line
names the last generation saved, or says that nothing was saved yet.

Result files are never overwritten by accident: without ``--resume`` or ``--overwrite``,
an ``--out`` that holds any file a run writes (``best.pt``, ``history.csv``,
``checkpoint``, ``convergence.png``, ``heldout.json``, ``best-vs-strombom.mp4``) is
refused naming it; ``--overwrite`` deletes those files (only those) before the run.  A
write that fails (a full disk) is one line and exit status 2; the files of the last
saved generation stay as they were.

The GA and run options are made from the fields of :mod:`evolve.core.config` (see
:mod:`evolve.cli.common`); an error that names a field is reported under its flag.

What a run prints (the rest of this docstring is also the epilog of ``--help``):

The first line (stdout) names the settings, e.g.

  evolve: debie2021, N=20, actuation noise 0.6 (displacement), perception noise
  0.0; M=20, G=20, T=10, elite 1, sigma=0.3162, 10 episodes/eval (racing
  3/5/10), 50 validation episodes, D=final, seed 0; process pool (2 workers);
  out runs/noise-0.6-seed-0

  N              sheep (--sheep)
  (displacement) the reading of the actuation noise, Eqs. 15-16 (--noise-model)
  M              individuals per generation, the population (--population;
                 not the dogs of --dogs)
  G              generations (--generations)
  T              parents: the floor(truncation x M) fittest may parent
                 offspring (--truncation)
  elite          fittest carried unchanged into the next generation (--elite)
  sigma          mutation standard deviation (--sigma)
  episodes/eval  episodes per fitness evaluation (--episodes-per-eval)
  racing a/b/c   episodes an individual has run after each racing stage
                 (--racing-stages; one number: no racing)
  D              the distance of Eq. 14: final or mean GCM-goal distance
                 (--distance)
  seed           the run seed (--seed); then the backend and the output folder

With --algorithm cmaes the searcher reads "CMA-ES (pycma), popsize M=20,
G=20, sigma0=0.3162" (sigma0: the initial step size, --sigma) instead of
M, G, T, elite and sigma.

Then one line per generation: best, mean, median and worst training fitness
(Eq. 14, each individual's mean over the episodes it ran; best is the top-ranked
individual's), best-so-far (the run's highest best), best success (training
success rate of the network the run would return now), wall time and ETA.  The
progress bar (stderr) shows the racing stage and, among that stage's
evaluations so far, stage-max and stage-mean: fitness on that stage's episodes
only, so not the line's best and mean.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from shepherd2d.cli.common import (
    OneLineParser,
    UsageError,
    add_scenario_args,
    scenario_from_args,
)
from shepherd2d.fileio import OutputError
from shepherd2d.scenario import Scenario

from ..core.config import EvolveConfig, GAConfig, RunConfig
from .common import (
    BACKEND_FLAGS,
    OUT_RULE,
    HelpFormatter,
    Option,
    add_backend_options,
    add_field_options,
    check_unused_settings,
    check_video_tools,
    claimed_out,
    command_main,
    describe_scenario_defaults,
    field_values,
    option_flags,
    remove_stale_temporaries,
    stderr_is_terminal,
    stop_status,
    write_stop_line,
)

OUTPUT_KEY = (__doc__ or "").partition("What a run prints (")[2].partition("\n\n")[2]
"""The key of what a run prints (the end of the module docstring): the epilog of
``--help``."""

GA_OPTIONS: tuple[Option, ...] = (
    (EvolveConfig, "algorithm"),
    (GAConfig, "population"),
    (EvolveConfig, "generations"),
    (GAConfig, "truncation"),
    (GAConfig, "elite"),
    (GAConfig, "sigma"),
    (EvolveConfig, "episodes_per_eval"),
    (EvolveConfig, "racing_stages"),
    (EvolveConfig, "validation_episodes"),
    (EvolveConfig, "validation_candidates"),
    (EvolveConfig, "validation_scope"),
    (EvolveConfig, "start"),
    (EvolveConfig, "distance"),
    (GAConfig, "seed"),
)
"""The options of the searcher (GA or CMA-ES) and its fitness, in help order."""
RUN_OPTIONS: tuple[Option, ...] = ((RunConfig, "heldout"),)
"""Run settings offered among the running options."""
FLAGS = {**BACKEND_FLAGS, **option_flags(GA_OPTIONS), **option_flags(RUN_OPTIONS)}
"""``field -> flag`` of every setting an option gives."""


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evolve`` (``python -m evolve``)."""
    parser = OneLineParser(
        prog="evolve",
        description="Evolve a drive/collect/rest selector, Algorithm 1 of the paper "
        "(also `python -m evolve`).",
        epilog=OUTPUT_KEY,
        formatter_class=HelpFormatter,
    )
    add_scenario_args(parser)
    describe_scenario_defaults(parser)
    ga = parser.add_argument_group("genetic algorithm (or CMA-ES: --algorithm cmaes)")
    add_field_options(ga, GA_OPTIONS)
    run = parser.add_argument_group("running")
    add_backend_options(run)
    run.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"output folder (default: runs/noise-N-seed-S); {OUT_RULE}",
    )
    run.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its checkpoint (an error if there is none)",
    )
    run.add_argument(
        "--overwrite", action="store_true", help="start afresh even if --out already holds a run"
    )
    add_field_options(run, RUN_OPTIONS)
    run.add_argument("--no-video", action="store_true", help="skip the comparison video")
    run.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def default_out(scenario: Scenario, seed: int) -> Path:
    """``runs/[SCENARIO-]noise-N[-perception-P]-seed-S``: the folder without ``--out``."""
    prefix = "" if scenario.name == "debie2021" else f"{Path(scenario.name).stem}-"
    name = f"{prefix}noise-{scenario.actuation_noise!r}"
    if scenario.perception_noise > 0:
        name += f"-perception-{scenario.perception_noise!r}"
    return Path("runs") / f"{name}-seed-{seed}"


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """The run's settings from the options (a :class:`ConfigError` names a bad field)."""
    options = (*GA_OPTIONS, *RUN_OPTIONS)
    return RunConfig(
        scenario=scenario_from_args(args),
        ga=GAConfig(**field_values(args, GAConfig, options)),
        **field_values(args, EvolveConfig, options),
        **field_values(args, RunConfig, options),
    )


def run_command(args: argparse.Namespace) -> int:
    """The run the options describe (resumed with ``--resume``); the exit status."""
    from ..core.backends import check_backend

    config = config_from_args(args)
    check_unused_settings(config, FLAGS)
    check_backend(args.workers, args.ray)  # before any file: a bad count or address starts nothing
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite: choose one")
    if not args.no_video:
        check_video_tools("--no-video")
    out = args.out if args.out is not None else default_out(config.scenario, args.seed)
    with claimed_out(out, default=args.out is None, prog="evolve"):
        return _run_claimed(args, config, out)


def _run_claimed(args: argparse.Namespace, config: RunConfig, out: Path) -> int:
    """The run, once ``out`` is this run's alone: the folder's contents checked, then the
    generations, the held-out comparison and the video."""
    from ..core.backends import make_backend
    from ..core.run import Evolution, Observer, RunState
    from ..watch.checkpoint import RunFiles, load_checkpoint
    from ..watch.observers import GenerationLines, ProgressBar, print_line
    from ..watch.report import END_FILES, RESULT_FILES, finish

    checkpoint = out / "checkpoint"
    remove_stale_temporaries(out, RESULT_FILES)  # what a killed run left half written
    state: RunState | None = None
    if args.resume:
        if not checkpoint.exists():
            raise UsageError(f"{checkpoint}: no checkpoint to resume (run without --resume)")
        state = load_checkpoint(checkpoint, config)
        if state.completed > config.generations:
            raise UsageError(
                f"{checkpoint}: the run already has {state.completed} "
                f"generations, more than --generations {config.generations}"
            )
    elif checkpoint.exists() and not args.overwrite:
        raise UsageError(
            f"{out}: already holds a run (checkpoint); continue it with --resume, "
            f"replace it with --overwrite, or choose another --out"
        )
    elif not args.overwrite:
        found = existing_results(out, RESULT_FILES)
        if found:
            raise UsageError(
                f"{out}: already holds {found[0]} (results of an earlier run, no checkpoint "
                f"to resume); replace them with --overwrite, or choose another --out"
            )
    if args.overwrite:  # every check has passed: no result of the old run may stay behind
        remove_results(out, RESULT_FILES)
    files = RunFiles(out, config, saved=state.completed if state is not None else 0)
    if state is not None:
        if state.completed < config.generations and state.reopen is not None:
            # a finished run goes on: its end (comparison, figure, video) is no longer it
            remove_results(out, END_FILES, flag="--resume")
        state.continue_to(config.generations)
        files.rewrite(state)  # the logs hold exactly the checkpoint's generations
    backend = make_backend(args.workers, args.ray)
    progress = not args.no_progress and stderr_is_terminal()
    observers: list[Observer] = []
    if progress:
        observers.append(ProgressBar(plan=config.racing_plan(), generations=config.generations))
    observers.append(files)
    observers.append(GenerationLines(generations=config.generations, echo=print_line))
    with backend:
        evo = Evolution(config, backend, state=state, observers=observers)
        sc = config.scenario
        done = evo.state.completed
        searcher = (
            f"M={config.ga.population}, G={config.generations}, T={config.ga.parents}, "
            f"elite {config.ga.elite}, sigma={config.ga.sigma:.4g}, "
            if config.algorithm == "ga"
            else f"CMA-ES (pycma), popsize M={config.ga.population}, G={config.generations}, "
            f"sigma0={config.ga.sigma:.4g}, "
        )
        print_line(
            f"evolve: {sc.name}, N={sc.n_sheep}, actuation noise {sc.actuation_noise} "
            f"({sc.model.noise_model}), perception noise {sc.perception_noise}; "
            f"{searcher}"
            f"{config.episodes_per_eval} episodes/eval (racing "
            f"{'/'.join(map(str, config.racing_counts()))}), {config.validation_episodes} "
            f"validation episodes, D={config.distance}, seed "
            f"{config.ga.seed}; {backend.describe()}; out {out}"
            + (f"; resuming after generation {done}" if args.resume else "")
        )
        try:
            evo.train()
            best = evo.state.best or {}
            if "validation_fitness" in best:
                print_line(
                    f"chosen: generation {best['generation']}, validation fitness "
                    f"{best['validation_fitness']:.4f}, success "
                    f"{best['validation_success_rate']:.0%} on {config.validation_episodes} "
                    "validation episodes"
                )
            if best.get("flagged"):
                print(
                    f"warning: {out}/best.pt never succeeds on the {config.validation_episodes}"
                    " validation episodes (flagged in its metadata)",
                    file=sys.stderr,
                )
            finish(
                evo,
                out,
                video=not args.no_video,
                progress=progress,
                echo=print_line,
                files=files,
            )
        except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM (Terminated)
            write_stop_line(exc, _stop_hint(files.saved))
            return stop_status(exc)
        except OutputError as exc:  # a write failed (a full disk): say what is kept
            if files.saved == 0:
                raise
            raise OutputError(
                f"{exc}; {out} keeps generation {files.saved} (once there is room, continue "
                "with the same command and --resume)"
            ) from None
    print_line(
        f"wrote {out}/: best.pt, history.csv, checkpoint, "
        + ("cmaes.jsonl, " if config.algorithm == "cmaes" else "")
        + "convergence.png"
        + (", heldout.json" if config.heldout > 0 else "")
    )
    return 0


def _stop_hint(saved: int) -> str:
    """What the stop line says when ``saved`` generations are on disk (a generation counts
    as done only once its files are written, validation included)."""
    if saved == 0:
        return " during generation 1; nothing saved yet (run the same command again)"
    return f" after generation {saved}; continue with the same command and --resume"


def existing_results(out: Path, names: Sequence[str]) -> list[str]:
    """The files of ``names`` that ``out`` holds (none if ``out`` is not a folder); a
    link counts, dangling or not (a run would write through it)."""
    if not out.is_dir():
        return []
    return [name for name in names if (out / name).exists() or (out / name).is_symlink()]


def remove_results(out: Path, names: Sequence[str], *, flag: str = "--overwrite") -> None:
    """Delete the result files of an earlier run (``--overwrite``); a link is removed, not
    the file it names."""
    for name in names:
        path = out / name
        if path.is_symlink() or path.is_file():
            try:
                path.unlink()
            except OSError as exc:
                raise OutputError(f"{flag}: cannot remove {path} ({exc.strerror or exc})") from None


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evolve`` with ``argv`` (default: the process's arguments); the exit status."""
    from ..watch.checkpoint import CheckpointError

    return command_main(argv, build_parser(), run_command, flags=FLAGS, errors=(CheckpointError,))
