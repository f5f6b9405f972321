"""``python -m evolve``: evolve a drive/collect/rest selector (Algorithm 1 of the paper).

Example: ``python -m evolve --noise 0.6`` (20 x 20 generations, 10 episodes per
evaluation, all cores) writes ``runs/noise-0.6-seed-0/``.  Bad input (impossible option,
unwritable folder, corrupt checkpoint, ``--resume`` without a checkpoint) prints one line
on stderr and exits with status 2 without touching files already written.

Output folders (the rule of every command of the project): a command creates at most the
last component of an output path; everything above it must exist and be writable.  The
folder is checked with a probe file before any work starts.  (The default folder,
``runs/NAME``, also creates ``runs/`` in the current folder.)

Ctrl-C (SIGINT) or SIGTERM stop the run after the last finished generation: the
checkpoint stays intact, one line says how to continue (the same command with
``--resume``), and the exit status is 130 (Ctrl-C) or 143 (SIGTERM).

The GA and run options are made from the fields of :mod:`evolve.config` (flag = field
name with dashes, help = the field's docstring, default = the field's default); an error
that names a field is reported under its flag.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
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
    (EvolveConfig, "racing_stages"),
    (EvolveConfig, "validation_episodes"),
    (EvolveConfig, "validation_candidates"),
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


EXIT_TERMINATED = 128 + signal.SIGTERM
"""Exit status after SIGTERM (143)."""
OUT_RULE = (
    "a command creates at most the last folder of this path; everything above it must "
    "exist and be writable"
)
"""The output-folder rule, as the ``--out`` help texts state it."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that a command stops as after Ctrl-C (the
    same clean-up and resume hint), but exits with :data:`EXIT_TERMINATED`."""


def stop_word(exc: KeyboardInterrupt) -> str:
    """``terminated`` (SIGTERM) or ``interrupted`` (Ctrl-C), to start the stop line."""
    return "terminated" if isinstance(exc, Terminated) else "interrupted"


def stop_status(exc: KeyboardInterrupt) -> int:
    """The exit status of a stop: 143 after SIGTERM, 130 after Ctrl-C."""
    return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


def write_stop_line(exc: KeyboardInterrupt, text: str) -> None:
    """The one stderr line of a stop: ``interrupted``/``terminated`` then ``text`` (after
    Ctrl-C on a fresh line, as the terminal has echoed ``^C``)."""
    lead = "" if isinstance(exc, Terminated) else "\n"
    sys.stderr.write(f"{lead}{stop_word(exc)}{text}\n")


def _ignore_signal(signum: int, frame: Any) -> None:
    """A second SIGTERM while the first one is being handled: the command is already
    stopping (a Python-level handler, so child processes start with the default)."""


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM raises :class:`Terminated` in the main thread (once), so a
    command shuts its workers down and keeps its finished work as after Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, _ignore_signal)
        raise Terminated

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_guarded(
    command: Callable[[], int],
    flags: dict[str, str],
    errors: tuple[type[Exception], ...] = (),
    *,
    hint: str = "",
) -> int:
    """Run ``command``; bad input (the usual kinds plus ``errors``) becomes one stderr line
    and :data:`EXIT_USAGE`; Ctrl-C or SIGTERM the line ``interrupted`` or ``terminated``
    followed by ``hint``, and :data:`EXIT_INTERRUPTED` or :data:`EXIT_TERMINATED`."""
    from policies import PolicyError

    try:
        with sigterm_as_interrupt():
            return command()
    except FieldError as exc:
        sys.stderr.write(f"error: {field_message(exc, flags)}\n")
        return EXIT_USAGE
    except (ScenarioError, PolicyError, OutputError, UsageError, *errors) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        write_stop_line(exc, hint)
        return stop_status(exc)
    except BrokenPipeError:
        return 0


def command_main(
    argv: Sequence[str] | None,
    build: Callable[[], tuple[argparse.ArgumentParser, dict[str, str]]],
    command: Callable[[argparse.Namespace], int],
    errors: tuple[type[Exception], ...] = (),
    *,
    hint: str = "",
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
    return run_guarded(lambda: command(args), flags, errors, hint=hint)


def _probe(folder: Path) -> None:
    """Create and remove a temporary file in ``folder`` (OSError if that fails)."""
    fd, probe = tempfile.mkstemp(prefix=".write-test.", dir=folder)
    os.close(fd)
    os.unlink(probe)


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_out(out: Path, flag: str = "--out") -> None:
    """:class:`OutputError` unless ``out`` may be used as an output folder, without
    creating anything: an existing writable folder, or a new name in an existing
    writable folder (the rule of :data:`OUT_RULE`)."""
    where = f"{flag} {out}"
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise OutputError(f"{where}: exists and is not a folder")
        folder = out
    else:
        folder = out.parent if str(out.parent) else Path(".")
        if not folder.exists():
            raise OutputError(
                f"{where}: folder {folder} does not exist (create it first: a command "
                f"creates only the last folder of an output path)"
            )
        if not folder.is_dir():
            raise OutputError(f"{where}: {folder} is not a folder")
    try:
        _probe(folder)
    except OSError as exc:
        raise OutputError(f"{where}: cannot write in {folder} ({_reason(exc)})") from None


def prepare_out(out: Path, flag: str = "--out", *, default: bool = False) -> None:
    """Check ``out`` (:func:`check_out`) and create it: only its last component, or also
    its parent when ``out`` is a command's default (``runs/NAME``)."""
    if default and not out.parent.exists():
        try:
            out.parent.mkdir(parents=True)
        except OSError as exc:
            raise OutputError(
                f"{flag} {out}: cannot create {out.parent} ({_reason(exc)})"
            ) from None
    check_out(out, flag)
    try:
        out.mkdir(exist_ok=True)
        _probe(out)
    except OSError as exc:
        raise OutputError(f"{flag} {out}: cannot write there ({_reason(exc)})") from None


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
        "--out",
        type=Path,
        default=None,
        help=f"output folder (default runs/noise-N-seed-S); {OUT_RULE}",
    )
    run.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its checkpoint (an error if there is none)",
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
    prepare_out(out, default=args.out is None)
    backend = make_backend(args.workers, args.ray)
    progress = not args.no_progress
    observers: list[Observer] = []
    if progress:
        observers.append(
            ProgressBar(
                population=sum(alive for alive, _ in config.racing_plan()),
                generations=config.generations,
            )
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
            finish(evo, out, video=not args.no_video, progress=progress, echo=print_line)
        except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM (Terminated)
            write_stop_line(exc, _stop_hint(evo.state.completed))
            return stop_status(exc)
    print_line(
        f"wrote {out}/: best.pt, history.csv, checkpoint, convergence.png"
        + (", heldout.json" if config.heldout > 0 else "")
    )
    return 0


def _stop_hint(completed: int) -> str:
    """What the stop line says after ``completed`` generations are saved."""
    if completed == 0:
        return " during generation 1; nothing saved yet (run the same command again)"
    return f" after generation {completed}; continue with the same command and --resume"


def main(argv: Sequence[str] | None = None) -> int:
    from .checkpoint import CheckpointError

    return command_main(argv, build_parser, run_command, (CheckpointError,))
