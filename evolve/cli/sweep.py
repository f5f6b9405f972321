"""``evolve-sweep`` (``python -m evolve.sweep``): the paper's experiments in one command.

The sweep itself (Section V, Figures 1-5) is :mod:`evolve.study.sweep`; with
``--sensitivity`` it runs once per reading of the noise (:mod:`evolve.study.sensitivity`).
The settings options are made from the fields of :class:`evolve.core.config.SweepConfig`
(see :mod:`evolve.cli.common`); ``--quick`` is an explicit preset (:data:`QUICK`) for CI,
which fills in only the options not given (a given one is honoured, never replaced).
Bad input prints one line on stderr and exits with status 2, a job that fails twice exits
with status 1 (``--resume`` retries it).

The output folder.  Without ``--out`` a sweep writes ``runs/sweep-[SCENARIO-]KIND-HASH``
(HASH: ten hex digits of the settings), never a tracked folder of the project such as
``results/``.  ``--out`` and ``--install-policies`` follow the rule of every command: a
command creates at most the last folder of an output path; everything above it must
exist and be writable (checked with a probe file before any work starts).  Into a folder
that is not empty the sweep writes only when told:

- the folder holds this sweep (every finished job file in it is a job of this command
  with the same spec; without job files, its ``sweep.json`` records the same settings):
  ``--resume`` continues it, ``--overwrite`` redoes it, neither is an error;
- it holds a sweep of other settings: ``--overwrite`` replaces it, ``--resume`` and
  neither are errors;
- it holds no sweep but other files: ``--overwrite`` writes the sweep beside them,
  ``--resume`` and neither are errors.

``--resume`` on a folder without a sweep is an error.  A sensitivity study records its
definition in ``OUT/sensitivity.json`` when it starts; ``--resume`` with another one is
refused naming the option (:func:`evolve.study.sensitivity.check_study_folder`).
``--overwrite`` deletes only what a sweep writes (``jobs/ga/*.json``,
``jobs/eval/*.json``, ``results.csv``, ``summary.csv``, ``convergence.csv``,
``claims.json``, ``sweep.json``, the five figures and ``best/*noise-*.pt``), after every
check has passed; any other file stays.

Ctrl-C or SIGTERM stop the sweep: finished jobs are kept, the pool is shut down, one line
says to continue with the same command and ``--resume``; exit status 130 or 143.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shepherd2d.cli.common import (
    OneLineParser,
    UsageError,
    add_scenario_args,
    number_text_reader,
    only_with,
    scenario_from_args,
)
from shepherd2d.fileio import files_besides_claim, is_claim_file
from shepherd2d.params import Range, shown

from ..core.backends import check_backend
from ..core.config import MAX_LEVELS, EvolveConfig, GAConfig, SweepConfig
from ..study.jobs import SAME_FAILURE, JobStoreError
from ..study.sensitivity import (
    LONG_BUDGET,
    READINGS,
    Variant,
    check_study_folder,
    run_sensitivity,
    variants,
)
from ..study.sweep import (
    FolderState,
    SweepFailed,
    default_sweep_folder,
    inspect_folder,
    job_files,
    remove_sweep_files,
    run_sweep,
)
from .common import (
    BACKEND_FLAGS,
    OUT_RULE,
    HelpFormatter,
    Option,
    add_backend_options,
    add_field_options,
    check_out,
    check_unused_settings,
    claimed_folders,
    claimed_out,
    command_main,
    describe_scenario_defaults,
    field_values,
    option_flags,
    stop_status,
    write_stop_line,
)

EXIT_FAILED = 1
"""Exit status when jobs failed twice (the finished ones are kept for ``--resume``)."""
SWEEP_OPTIONS: tuple[Option, ...] = (
    (EvolveConfig, "algorithm"),
    (SweepConfig, "runs"),
    (GAConfig, "population"),
    (EvolveConfig, "generations"),
    (GAConfig, "sigma"),
    (EvolveConfig, "episodes_per_eval"),
    (EvolveConfig, "racing_stages"),
    (EvolveConfig, "validation_episodes"),
    (EvolveConfig, "validation_candidates"),
    (EvolveConfig, "validation_scope"),
    (EvolveConfig, "start"),
    (SweepConfig, "eval_episodes"),
    (GAConfig, "seed"),
)
"""The settings the sweep's command line offers, in help order."""
FLAGS = {**BACKEND_FLAGS, "levels": "--noise-levels", **option_flags(SWEEP_OPTIONS)}
"""``field -> flag`` of every setting an option gives (``levels``: see :func:`_level_flag`)."""
DEFAULT_LEVELS = "0:1:0.1"
LONG_BUDGETS = Range(0, 1_000_000)
"""``--long-budget``: 0 (not run) or a step budget in [2, 10^6] (one step is no episode)."""
QUICK: dict[str, Any] = {
    "levels": [0.0, 0.6],
    "runs": 2,
    "population": 6,
    "generations": 4,
    "episodes_per_eval": 1,
    "validation_episodes": 4,
    "eval_episodes": 8,
    "max_steps": 1500,
}
"""``--quick``: a tiny sweep (CI); these values stand for the settings options not given
(an option given beside ``--quick`` is honoured, never silently replaced)."""
QUICK_OPTIONS = tuple(name for _, name in SWEEP_OPTIONS if name in QUICK)
"""The settings options ``--quick`` presets (its levels and step budget are ``None``
when not given, so need no placeholder)."""
_NOT_GIVEN = object()
"""Placeholder of an option the command line did not give (see :class:`SweepParser`)."""


class SweepParser(OneLineParser):
    """The sweep's parser: it also notes which of ``--quick``'s settings were given
    (``args.given``), as a given value must win over the preset even when it equals the
    option's default."""

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        namespace = namespace if namespace is not None else argparse.Namespace()
        for dest in QUICK_OPTIONS:  # argparse fills in a default only where nothing is set
            if not hasattr(namespace, dest):
                setattr(namespace, dest, _NOT_GIVEN)
        parsed, extras = super().parse_known_args(args, namespace)
        parsed.given = {d for d in QUICK_OPTIONS if getattr(parsed, d) is not _NOT_GIVEN}
        for dest in QUICK_OPTIONS:
            if getattr(parsed, dest) is _NOT_GIVEN:
                setattr(parsed, dest, self.get_default(dest))
        return parsed, extras


def parse_levels(text: str, flag: str = "--noise-levels") -> list[float]:
    """``A:B:STEP`` (inclusive of B) or a comma list; every level in [0, 1]."""
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError
            a, b, step = (float(p) for p in parts)
            if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(step)):
                raise ValueError
            if step <= 0:
                raise UsageError(f"{flag}: STEP must be positive, got {text!r}")
            if b < a:
                raise UsageError(f"{flag}: B must be >= A in A:B:STEP, got {text!r}")
            span = (b - a) / step  # inf for a tiny STEP: judged before any list is built
            count = math.floor(span + 1e-9) + 1 if span <= MAX_LEVELS else math.inf
            if count > MAX_LEVELS:
                raise UsageError(
                    f"{flag}: {shown(text)} gives {span + 1:.3g} levels, more than "
                    f"{MAX_LEVELS} (a 0.01 grid over [0, 1])"
                )
            levels = [round(a + i * step, 6) for i in range(int(count))]
        else:
            parts = text.split(",")
            if len(parts) > MAX_LEVELS:
                raise UsageError(
                    f"{flag}: {len(parts)} levels, more than {MAX_LEVELS} (a 0.01 grid over [0, 1])"
                )
            levels = [float(p) for p in parts]
            if not all(math.isfinite(v) for v in levels):
                raise ValueError
    except UsageError:
        raise
    except ValueError:
        raise UsageError(
            f"{flag}: expected A:B:STEP (e.g. 0:1:0.1) or a comma list, got {text!r}"
        ) from None
    for v in levels:
        if not 0.0 <= v <= 1.0:
            raise UsageError(f"{flag}: levels must lie in [0, 1], got {v:g}")
    if len(set(levels)) != len(levels):
        raise UsageError(f"{flag}: repeated level in {text!r}")
    return levels


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evolve-sweep`` (``python -m evolve.sweep``)."""
    p = SweepParser(
        prog="evolve-sweep",
        description="The paper's experiments (Section V, Figures 1-5) in one command "
        "(also `python -m evolve.sweep`).",
        formatter_class=HelpFormatter,
    )
    add_scenario_args(p)
    describe_scenario_defaults(p)
    # refused where the sweep sets them itself, and said so here
    only_with(p, "--noise", "with --perception-levels, an actuation sweep sets it per level")
    only_with(
        p, "--perception-noise", "without --perception-levels, a perception sweep sets it per level"
    )
    only_with(p, "--noise-model", "without --sensitivity, which sets it per sweep")
    p.add_argument(
        "--noise-levels",
        default=None,
        metavar="A:B:STEP",
        help=f"actuation noise levels, or a comma list (default: {DEFAULT_LEVELS})",
    )
    p.add_argument(
        "--perception-levels",
        default=None,
        metavar="A:B:STEP",
        help="sweep perception noise at these levels instead, the actuation noise fixed by "
        "--noise or 0 (default: an actuation sweep)",
    )
    add_field_options(p, SWEEP_OPTIONS)
    add_backend_options(p)
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: runs/sweep-[SCENARIO-]KIND-HASH, HASH from the "
        f"settings); {OUT_RULE}; a folder that is not empty needs --resume or --overwrite",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="tiny sweep (CI): 2 levels, 2 runs, population 6, 4 generations, 1500 steps; "
        "a settings option given as well is honoured",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep in --out, skipping its finished jobs (an error if --out "
        "holds no sweep, or one of other settings)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="first delete what a sweep writes in --out (jobs/, the CSVs, claims.json, "
        "sweep.json, figures, best/*noise-*.pt); other files are kept",
    )
    p.add_argument(
        "--install-policies",
        type=Path,
        default=None,
        metavar="DIR",
        help="also copy the best policy per level there (e.g. policies/trained); "
        "only DIR itself may be created (default: copied nowhere)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    sens = p.add_argument_group("sensitivity study (evolve.study.sensitivity)")
    sens.add_argument(
        "--sensitivity",
        action="store_true",
        help="run the sweep once per noise reading (and once more under --long-budget), each "
        "in its own sub-folder of --out, then write --out/claims.csv with every claim's verdict",
    )
    sens.add_argument(
        "--readings",
        default=None,
        metavar="A,B",
        help=f"with --sensitivity: the readings compared (default: {','.join(READINGS)})",
    )
    sens.add_argument(
        "--long-budget",
        type=number_text_reader(LONG_BUDGETS, whole=True, check=False),  # 1 refused below
        default=None,
        metavar="STEPS",
        help=f"with --sensitivity: the default reading again under this step budget "
        f"(default: {LONG_BUDGET}; 0: not run)",
    )
    return p


def config_from_args(args: argparse.Namespace) -> SweepConfig:
    """The sweep's settings from the options (a :class:`ConfigError` names a bad field)."""
    if args.noise_levels is not None and args.perception_levels is not None:
        raise UsageError("--noise-levels and --perception-levels: choose one")
    sweep = "perception" if args.perception_levels is not None else "actuation"
    if sweep == "actuation" and args.noise is not None:
        raise UsageError("--noise: an actuation sweep sets it per level (use --noise-levels)")
    if sweep == "perception" and args.perception_noise is not None:
        raise UsageError("--perception-noise: a perception sweep sets it per level")
    check_backend(args.workers, args.ray)  # before any file: a bad count or address starts nothing
    scenario = scenario_from_args(args)
    if sweep == "perception" and args.noise is None:
        scenario = scenario.replace(actuation_noise=0.0)
    values = {cls: field_values(args, cls, SWEEP_OPTIONS) for cls in (GAConfig, SweepConfig)}
    values[EvolveConfig] = field_values(args, EvolveConfig, SWEEP_OPTIONS)
    if args.perception_levels is not None:
        levels = parse_levels(args.perception_levels, "--perception-levels")
    elif args.noise_levels is not None:
        levels = parse_levels(args.noise_levels)
    else:
        levels = parse_levels(DEFAULT_LEVELS)
    if args.quick:
        given = args.noise_levels is not None or args.perception_levels is not None
        levels = levels if given else list(QUICK["levels"])
        levels = levels[:2] if not given else levels
        for cls, names in (
            (GAConfig, ("population",)),
            (EvolveConfig, ("generations", "episodes_per_eval", "validation_episodes")),
            (SweepConfig, ("runs", "eval_episodes")),
        ):
            given = getattr(args, "given", set())
            values[cls].update({name: QUICK[name] for name in names if name not in given})
        if args.max_steps is None:
            scenario = scenario.replace(max_steps=QUICK["max_steps"])
    return SweepConfig(
        scenario=scenario,
        sweep=sweep,
        levels=tuple(levels),
        ga=GAConfig(**values[GAConfig]),
        **values[EvolveConfig],
        **values[SweepConfig],
    )


def folder_state(cfg: SweepConfig, out: Path) -> FolderState:
    """:func:`evolve.study.sweep.inspect_folder`, the claim file of this command's own
    hold on the folder set aside (it is no file of any sweep)."""
    state = inspect_folder(cfg, out)
    return dataclasses.replace(
        state,
        empty=not files_besides_claim(out),
        foreign=tuple(name for name in state.foreign if not is_claim_file(name)),
    )


def check_folder(cfg: SweepConfig, out: Path, *, resume: bool, overwrite: bool) -> None:
    """:class:`UsageError` unless the sweep may write into ``out`` (the rules of the
    module docstring); reads only."""
    if resume and overwrite:
        raise UsageError("--resume and --overwrite: choose one")
    state = folder_state(cfg, out)
    if resume:
        if not state.sweep:
            raise UsageError(
                f"--resume: {out} holds no sweep to resume (no sweep.json, no finished "
                f"jobs); run without --resume"
            )
        if state.other is not None:
            raise UsageError(
                f"--resume: {out} holds a sweep of other settings ({state.other}); resume "
                f"with the same settings, or use --overwrite or another --out"
            )
        return
    if overwrite or state.empty:
        return
    if state.sweep and state.other is None:
        raise UsageError(
            f"--out {out}: already holds this sweep (or part of it); continue it with --resume, "
            f"redo it with --overwrite, or choose another --out"
        )
    if state.sweep:
        raise UsageError(
            f"--out {out}: holds a sweep of other settings ({state.other}); replace it "
            f"with --overwrite or choose another --out"
        )
    # files a sweep writes but no sweep.json or job to tell whose: name them too
    held = list(state.foreign) or sorted(p.name for p in out.iterdir() if not is_claim_file(p.name))
    shown = ", ".join(held[:3]) + (", ..." if len(held) > 3 else "")
    raise UsageError(
        f"--out {out}: not empty and holds no sweep ({shown}); choose a new or empty "
        f"folder, or --overwrite to write the sweep beside those files"
    )


def study_from_args(args: argparse.Namespace, cfg: SweepConfig) -> list[Variant]:
    """The sensitivity study's sweeps (:class:`UsageError` for bad or stray options)."""
    if not args.sensitivity:
        for flag, value in (("--readings", args.readings), ("--long-budget", args.long_budget)):
            if value is not None:
                raise UsageError(f"{flag}: only with --sensitivity")
        return []
    if args.out is None:
        raise UsageError("--sensitivity: give the study's folder with --out")
    if args.install_policies is not None:
        raise UsageError("--install-policies: a sensitivity study ships no policies")
    if args.perception_levels is not None:
        raise UsageError(
            "--sensitivity: compares actuation-noise readings; drop --perception-levels"
        )
    if args.noise_model is not None:
        raise UsageError("--noise-model: --sensitivity sets the reading per sweep (use --readings)")
    long_budget = LONG_BUDGET if args.long_budget is None else args.long_budget
    if long_budget == 1 or not LONG_BUDGETS.holds(long_budget):
        raise UsageError(f"--long-budget: must be 0 or lie in [2, 1000000], got {long_budget}")
    readings = ",".join(READINGS) if args.readings is None else args.readings
    try:
        return variants(readings.split(","), cfg.scenario.max_steps, long_budget or None)
    except ValueError as exc:
        raise UsageError(f"--readings: {exc}") from None


def run_command(args: argparse.Namespace) -> int:
    """The sweep (or sensitivity study) the options describe; the exit status."""
    cfg = config_from_args(args)
    check_unused_settings(cfg, FLAGS)
    study = study_from_args(args, cfg)
    out = args.out if args.out is not None else default_sweep_folder(cfg)
    if args.out is not None:
        check_out(out)  # unusable folders first: they are not read
    if args.install_policies is not None:
        check_out(args.install_policies, "--install-policies")
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite: choose one")
    sweeps = [(v.config(cfg), out / v.name) for v in study] or [(cfg, out)]
    # the folder (and a study's every sweep folder) is this command's alone from here
    with claimed_out(out, default=args.out is None, prog="evolve-sweep"):
        return _run_claimed(args, cfg, study, out, sweeps)


def _run_claimed(
    args: argparse.Namespace,
    cfg: SweepConfig,
    study: list[Variant],
    out: Path,
    sweeps: list[tuple[SweepConfig, Path]],
) -> int:
    started = [folder for _, folder in sweeps if files_besides_claim(folder)]
    if study and args.resume and not started and not (out / "sensitivity.json").exists():
        raise UsageError(
            f"--resume: {out} holds no sensitivity study to resume; run without --resume"
        )
    with claimed_folders([folder for _, folder in sweeps if folder != out], prog="evolve-sweep"):
        if study:  # the study's own definition first: it names the option that differs
            try:
                check_study_folder(out, study, resume=args.resume, overwrite=args.overwrite)
            except ValueError as exc:
                raise UsageError(str(exc)) from None
        for one_cfg, folder in sweeps:
            # a study resumes the sweeps it has begun and starts the others
            resume = args.resume and (not study or folder in started)
            check_folder(one_cfg, folder, resume=resume, overwrite=args.overwrite)
        for _, folder in sweeps:
            if args.overwrite:
                remove_sweep_files(folder)
        failures: dict[str, str] = {}

        def log(line: str) -> None:
            print(line, flush=True)
            same = SAME_FAILURE.match(line)
            if same:
                failures[same.group(1)] = line

        def one_sweep(one_cfg: SweepConfig, folder: Path) -> Any:
            return run_sweep(
                one_cfg,
                folder,
                workers=args.workers,
                ray=args.ray,
                resume=args.resume and (not study or folder in started),
                install=args.install_policies,
                figures=not args.no_figures,
                log=log,
            )

        try:
            if study:
                run_sensitivity(cfg, out, study, run=one_sweep)
            else:
                one_sweep(cfg, out)
        except SweepFailed as exc:
            if all(key in failures for key in exc.keys):
                # both attempts of every failed job ended the same way: so would a rerun
                sys.stderr.write(
                    f"error: {exc}, each twice the same way (so a rerun would fail too: "
                    "fix the cause above; the finished jobs are kept)\n"
                )
            else:
                sys.stderr.write(f"error: {exc}; rerun with --resume to retry them\n")
            return EXIT_FAILED
        except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM (evolve.cli.common.Terminated)
            if job_files(out) or (study and (out / "sensitivity.json").exists()):
                # a study is recorded from its start: the same command needs --resume then
                hint = "; finished jobs are kept, continue with the same command and --resume"
            else:
                hint = "; no job had finished (run the same command again)"
            write_stop_line(exc, hint)
            return stop_status(exc)
    return 0


def _level_flag(args: argparse.Namespace) -> dict[str, str]:
    """A bad ``levels`` field is reported under the flag that gave the levels."""
    return {"levels": "--perception-levels"} if args.perception_levels is not None else {}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evolve-sweep`` with ``argv`` (default: the process's arguments); the exit
    status."""
    return command_main(
        argv,
        build_parser(),
        run_command,
        flags=FLAGS,
        errors=(JobStoreError,),
        hint="; continue with the same command and --resume",
        more_flags=_level_flag,
    )
