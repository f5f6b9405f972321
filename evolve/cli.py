"""``python -m evolve``: evolve a drive/collect/rest selector (Algorithm 1 of the paper).

Example: ``python -m evolve --noise 0.6`` (20 x 20 generations, 10 episodes per
evaluation, all cores) writes ``runs/noise-0.6-seed-0/``.  Bad input (impossible option,
unwritable folder, corrupt checkpoint) prints one line on stderr and exits with
status 2 without touching files already written.

The GA and run options are made from the fields of :mod:`evolve.config` (flag = field
name with dashes, help = the field's docstring, default = the field's default); an error
that names a field is reported under its flag.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from shepherd2d.cli.common import (
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    OneLineParser,
    UsageError,
    add_scenario_args,
    scenario_from_args,
)
from shepherd2d.fileio import OutputError
from shepherd2d.scenario import Scenario, ScenarioError

from .config import EvolveConfig, FieldError, GAConfig, RunConfig, field_docs

Option = tuple[type, str]
"""A config class and one of its fields, offered as a command-line option."""

GA_OPTIONS: tuple[Option, ...] = (
    (GAConfig, "population"),
    (EvolveConfig, "generations"),
    (GAConfig, "truncation"),
    (GAConfig, "elite"),
    (GAConfig, "sigma"),
    (EvolveConfig, "episodes_per_eval"),
    (EvolveConfig, "distance"),
    (GAConfig, "seed"),
)
"""The options of the GA and its fitness, in help order."""
RUN_OPTIONS: tuple[Option, ...] = ((RunConfig, "heldout"),)
"""Run settings offered among the running options."""
BACKEND_FLAGS = {"workers": "--workers", "ray": "--ray"}
"""Backend settings (:class:`evolve.backends.BackendError` fields) and their flags."""

# ---------------------------------------------------------------------- options from fields


def flag_of(name: str) -> str:
    """The command-line flag of a config field (``episodes_per_eval`` ->
    ``--episodes-per-eval``)."""
    return "--" + name.replace("_", "-")


def _show(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def add_field_options(group: Any, options: Iterable[Option], flags: dict[str, str]) -> None:
    """One option per (config class, field), typed, defaulted and documented by the field;
    records ``field -> flag`` in ``flags``."""
    for cls, name in options:
        f = {f.name: f for f in dataclasses.fields(cls)}[name]
        default = f.default
        flag = flag_of(name)
        choices = f.metadata.get("choices")
        group.add_argument(
            flag,
            type=None if choices else type(default),
            choices=choices,
            default=default,
            help=f"{field_docs(cls)[name].rstrip('.')} (default {_show(default)})".replace(
                "%", "%%"
            ),
        )
        flags[name] = flag


def field_values(args: argparse.Namespace, cls: type, options: Iterable[Option]) -> dict[str, Any]:
    """The parsed values of the options that are fields of ``cls`` (others keep the
    field defaults when ``cls`` is built from them)."""
    return {name: getattr(args, name) for owner, name in options if owner is cls}


def field_message(exc: FieldError, flags: dict[str, str]) -> str:
    """``exc`` with its field replaced by the flag that sets it (if one does)."""
    flag = flags.get(exc.field)
    return str(exc) if flag is None else f"{flag}: {exc.detail}"


def run_guarded(
    command: Callable[[], int],
    flags: dict[str, str],
    errors: tuple[type[Exception], ...] = (),
    *,
    interrupted: str = "interrupted",
) -> int:
    """Run ``command``; bad input (the usual kinds plus ``errors``) becomes one stderr line
    and :data:`EXIT_USAGE`, Ctrl-C the line ``interrupted`` and :data:`EXIT_INTERRUPTED`."""
    from policies import PolicyError

    try:
        return command()
    except FieldError as exc:
        sys.stderr.write(f"error: {field_message(exc, flags)}\n")
        return EXIT_USAGE
    except (ScenarioError, PolicyError, OutputError, UsageError, *errors) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write(f"\n{interrupted}\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return 0


def command_main(
    argv: Sequence[str] | None,
    build: Callable[[], tuple[argparse.ArgumentParser, dict[str, str]]],
    command: Callable[[argparse.Namespace], int],
    errors: tuple[type[Exception], ...] = (),
    *,
    interrupted: str = "interrupted",
    more_flags: Callable[[argparse.Namespace], dict[str, str]] | None = None,
) -> int:
    """A whole command line: parse ``argv`` with the parser ``build`` makes (which also
    returns its ``field -> flag`` map), run ``command`` under :func:`run_guarded`.
    ``more_flags`` may name flags that depend on the options given."""
    parser, flags = build()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # bad options (already reported in one line) or --help
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    if more_flags is not None:
        flags.update(more_flags(args))
    return run_guarded(lambda: command(args), flags, errors, interrupted=interrupted)


def prepare_out(out: Path) -> None:
    """Create ``out`` if needed and prove it is writable (without touching its files)."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test.", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{out}: cannot write there ({exc.strerror or exc})") from None


# ---------------------------------------------------------------------- python -m evolve


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, str]]:
    """The parser and the ``field -> flag`` map of the options it made from configs."""
    parser = OneLineParser(prog="python -m evolve", description=__doc__.splitlines()[0])
    flags = dict(BACKEND_FLAGS)
    add_scenario_args(parser)
    ga = parser.add_argument_group("genetic algorithm")
    add_field_options(ga, GA_OPTIONS, flags)
    run = parser.add_argument_group("running")
    run.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes (default: all cores; 1 = in this process)",
    )
    run.add_argument(
        "--ray",
        default=None,
        metavar="auto|local|ADDRESS",
        help="run on Ray instead (the 'cluster' extra)",
    )
    run.add_argument(
        "--out", type=Path, default=None, help="output folder (default runs/noise-N-seed-S)"
    )
    run.add_argument(
        "--resume", action="store_true", help="continue the run in --out from its checkpoint"
    )
    run.add_argument(
        "--overwrite", action="store_true", help="start afresh even if --out already holds a run"
    )
    add_field_options(run, RUN_OPTIONS, flags)
    run.add_argument("--no-video", action="store_true", help="skip the comparison video")
    run.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser, flags


def default_out(scenario: Scenario, seed: int) -> Path:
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
    from .backends import check_workers, make_backend
    from .checkpoint import RunFiles, load_checkpoint
    from .observers import GenerationLines, ProgressBar, print_line
    from .report import finish
    from .run import Evolution, Observer, RunState

    config = config_from_args(args)
    check_workers(args.workers)
    out = args.out if args.out is not None else default_out(config.scenario, args.seed)
    checkpoint = out / "checkpoint"
    state: RunState | None = None
    if args.resume:
        if args.overwrite:
            raise UsageError("--resume and --overwrite: choose one")
        if out.exists() and not out.is_dir():
            raise OutputError(f"{out}: exists and is not a folder")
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
    prepare_out(out)
    backend = make_backend(args.workers, args.ray)
    progress = not args.no_progress
    observers: list[Observer] = []
    if progress:
        observers.append(
            ProgressBar(population=config.ga.population, generations=config.generations)
        )
    observers.append(RunFiles(out, config))
    observers.append(GenerationLines(generations=config.generations, echo=print_line))
    with backend:
        evo = Evolution(config, backend, state=state, observers=observers)
        sc = config.scenario
        done = evo.state.completed
        print_line(
            f"evolve: {sc.name}, N={sc.n_sheep}, actuation noise {sc.actuation_noise} "
            f"({sc.model.noise_model}), perception noise {sc.perception_noise}; "
            f"M={config.ga.population}, G={config.generations}, T={config.ga.parents}, "
            f"elite {config.ga.elite}, sigma={config.ga.sigma:.4g}, "
            f"{config.episodes_per_eval} episodes/eval, D={config.distance}, seed "
            f"{config.ga.seed}; {backend.describe()}; out {out}"
            + (f"; resuming after generation {done}" if args.resume else "")
        )
        try:
            evo.train()
        except KeyboardInterrupt:
            sys.stderr.write(
                f"\ninterrupted after generation {evo.state.completed}; continue "
                f"with the same command and --resume\n"
            )
            return EXIT_INTERRUPTED
        finish(evo, out, video=not args.no_video, progress=progress, echo=print_line)
    print_line(
        f"wrote {out}/: best.pt, history.csv, checkpoint, convergence.png"
        + (", heldout.json" if config.heldout > 0 else "")
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from .checkpoint import CheckpointError

    return command_main(argv, build_parser, run_command, (CheckpointError,))
