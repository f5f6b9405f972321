"""``python -m evolve``: evolve a drive/collect/rest selector (Algorithm 1 of the paper).

Example: ``python -m evolve --noise 0.6`` (20 x 20 generations, 10 episodes per
evaluation, all cores) writes ``runs/noise-0.6-seed-0/``.  Bad input (impossible option,
unwritable folder, corrupt checkpoint) prints one line on stderr and exits with
status 2 without touching files already written.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from shepherd2d.cli.common import OneLineParser, add_scenario_args, scenario_from_args
from shepherd2d.fileio import OutputError
from shepherd2d.scenario import Scenario, ScenarioError

from .backends import BackendError, make_backend
from .ga import GAConfig
from .run import Evolution, EvolveError, RunConfig, RunState, load_checkpoint

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m evolve", description=__doc__.splitlines()[0])
    add_scenario_args(parser)
    ga = parser.add_argument_group("genetic algorithm")
    ga.add_argument("--population", type=int, default=20, help="M individuals (default 20)")
    ga.add_argument("--generations", type=int, default=20, help="G generations (default 20)")
    ga.add_argument(
        "--truncation",
        type=float,
        default=0.5,
        help="fraction of the fittest that may parent offspring (default 0.5)",
    )
    ga.add_argument(
        "--elite", type=int, default=1, help="fittest individuals kept unchanged (default 1)"
    )
    ga.add_argument(
        "--sigma",
        type=float,
        default=math.sqrt(0.1),
        help="mutation standard deviation (default sqrt(0.1) = 0.316: the paper's 'variance 0.1')",
    )
    ga.add_argument(
        "--episodes-per-eval",
        type=int,
        default=10,
        help="episodes per fitness evaluation, the same seeds for every "
        "individual of a generation (default 10)",
    )
    ga.add_argument(
        "--distance",
        choices=("final", "mean"),
        default="final",
        help="D in Eq. 14: final GCM-goal distance (default) or its episode mean",
    )
    ga.add_argument("--seed", type=int, default=0, help="run seed (fixes everything)")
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
    run.add_argument(
        "--heldout",
        type=int,
        default=100,
        help="held-out episodes per policy for the final comparison (default 100)",
    )
    run.add_argument("--no-video", action="store_true", help="skip the comparison video")
    run.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def default_out(scenario: Scenario, seed: int) -> Path:
    prefix = "" if scenario.name == "debie2021" else f"{Path(scenario.name).stem}-"
    name = f"{prefix}noise-{scenario.actuation_noise!r}"
    if scenario.perception_noise > 0:
        name += f"-perception-{scenario.perception_noise!r}"
    return Path("runs") / f"{name}-seed-{seed}"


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


def run_command(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    config = RunConfig(
        scenario=scenario,
        ga=GAConfig(
            population=args.population,
            truncation=args.truncation,
            elite=args.elite,
            sigma=args.sigma,
            seed=args.seed,
        ),
        generations=args.generations,
        episodes_per_eval=args.episodes_per_eval,
        distance=args.distance,
        heldout=args.heldout,
    )
    config.validate()
    if args.workers is not None and args.workers < 1:
        raise EvolveError(f"--workers: must be at least 1, got {args.workers}")
    out = args.out if args.out is not None else default_out(scenario, args.seed)
    checkpoint = out / "checkpoint"
    state: RunState | None = None
    if args.resume:
        if args.overwrite:
            raise EvolveError("--resume and --overwrite: choose one")
        if out.exists() and not out.is_dir():
            raise OutputError(f"{out}: exists and is not a folder")
        state = load_checkpoint(checkpoint, config)
        if state.completed > config.generations:
            raise EvolveError(
                f"{checkpoint}: the run already has {state.completed} "
                f"generations, more than --generations {config.generations}"
            )
    elif checkpoint.exists() and not args.overwrite:
        raise EvolveError(
            f"{out}: already holds a run (checkpoint); continue it with --resume, "
            f"replace it with --overwrite, or choose another --out"
        )
    prepare_out(out)
    backend = make_backend(args.workers, args.ray)
    progress = not args.no_progress
    with backend:
        evo = Evolution(config, backend, out_dir=out, state=state, progress=progress)
        sc = config.scenario
        done = evo.state.completed
        print(
            f"evolve: {sc.name}, N={sc.n_sheep}, actuation noise {sc.actuation_noise} "
            f"({sc.model.noise_model}), perception noise {sc.perception_noise}; "
            f"M={config.ga.population}, G={config.generations}, T={config.ga.parents}, "
            f"elite {config.ga.elite}, sigma={config.ga.sigma:.4g}, "
            f"{config.episodes_per_eval} episodes/eval, D={config.distance}, seed "
            f"{config.ga.seed}; {backend.describe()}; out {out}"
            + (f"; resuming after generation {done}" if args.resume else ""),
            flush=True,
        )
        try:
            evo.train()
        except KeyboardInterrupt:
            sys.stderr.write(
                f"\ninterrupted after generation {evo.state.completed}; continue "
                f"with the same command and --resume\n"
            )
            return EXIT_INTERRUPTED
        evo.finish(video=not args.no_video)
    print(
        f"wrote {out}/: best.pt, history.csv, checkpoint, convergence.png"
        + (", heldout.json" if config.heldout > 0 else ""),
        flush=True,
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from policies import PolicyError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # bad options (already reported in one line) or --help
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        return run_command(args)
    except (ScenarioError, PolicyError, OutputError, EvolveError, BackendError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("\ninterrupted\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return 0
