"""``evolve-distill`` (``python -m evolve.distill``): the learned dog, by imitation of the
lookahead oracle (behaviour cloning, then DAgger rounds; :mod:`evolve.core.distill`).

Writes into ``--out`` (default ``runs/distill-[READING-]noise-X-seed-S``): ``rounds/`` (a
file per finished round: its labels and its network; a stopped run resumes from them with
``--resume``), ``curve.csv`` and ``curve.png`` (per round: labels, accuracy, validation
success, median steps and efficiency), ``learned.pt`` (the best round's network on
validation; run it with ``--policy learned:PATH``) and ``distill.json`` (settings, curve,
choice; written last: a folder without it holds an unfinished run).  The folder is claimed
for the run's life; one that holds a run is refused without ``--resume`` or
``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from shepherd2d.cli.common import (
    OneLineParser,
    UsageError,
    add_scenario_args,
    scenario_from_args,
)
from shepherd2d.fileio import write_files_atomic, write_text_atomic

from ..core.backends import check_workers, make_backend
from ..core.distill import (
    DistillConfig,
    RoundStore,
    check_cost,
    config_dict,
    distill,
    write_curve,
)
from .common import (
    OUT_RULE,
    HelpFormatter,
    check_out,
    claimed_out,
    command_main,
    stderr_is_terminal,
)

DEFAULTS = DistillConfig()
FLAGS = {
    "teacher": "--teacher",
    "rounds": "--rounds",
    "episodes": "--episodes",
    "label_every": "--label-every",
    "mixture": "--mixture",
    "temperature": "--temperature",
    "hidden": "--hidden",
    "epochs": "--epochs",
    "batch_size": "--batch-size",
    "learning_rate": "--learning-rate",
    "weight_decay": "--weight-decay",
    "validation_episodes": "--validation-episodes",
    "seed": "--seed",
    "workers": "--workers",
    "finetune_generations": "--finetune-generations",
    "finetune_population": "--finetune-population",
    "finetune_episodes": "--finetune-episodes",
    "finetune_sigma": "--finetune-sigma",
    "validate_every": "--validate-every",
    "episodes x teacher": "--episodes",
}
FILES = (
    "learned.pt",
    "curve.csv",
    "curve.png",
    "distill.json",
    "finetune.json",
    "invocations.json",
)
INVOCATIONS = "invocations.json"
"""Every invocation that ran in the folder (its command, UTC start and seconds so far,
rewritten after each round): a resumed run's time is the sum, not its last call's."""


def earlier_invocations(out: Path) -> list[dict[str, Any]]:
    """The invocations recorded in ``out`` before this one ([] for none or an unreadable
    record: it is bookkeeping, and a resume must not fail on it)."""
    try:
        rows = json.loads((out / INVOCATIONS).read_text())
    except (OSError, ValueError):
        return []
    ok = isinstance(rows, list) and all(
        isinstance(r, dict) and isinstance(r.get("seconds"), int | float) for r in rows
    )
    return rows if ok else []


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evolve-distill`` (``python -m evolve.distill``)."""
    parser = OneLineParser(
        prog="evolve-distill",
        description="Train the learned dog: a network over the flock observation, imitating "
        "the lookahead oracle (behaviour cloning on its episodes, then DAgger rounds where the "
        "network drives and the oracle labels what it visits); the best round on validation "
        "seeds is written as learned.pt (--policy learned:PATH). Also `python -m evolve.distill`.",
        formatter_class=HelpFormatter,
    )
    add_scenario_args(parser)
    group = parser.add_argument_group("distillation")
    group.add_argument("--teacher", default=DEFAULTS.teacher,
                       help="the oracle imitated, lookahead[:horizon=H,every=E]")  # fmt: skip
    for name, text in (
        ("rounds", "DAgger rounds after the first (round 0 clones the oracle's episodes)"),
        ("episodes", "training episodes per round"),
        ("label_every", "steps between two labelled states of an episode the network drives"),
        ("epochs", "passes over all labels in each round's training"),
        ("batch_size", "labels per gradient step"),
        ("validation_episodes", "validation episodes per round (they choose the round)"),
        ("seed", "seed of the run (its training seeds and initial weights)"),
        ("finetune_generations", "CMA-ES generations after the imitation (0: none)"),
        ("finetune_population", "networks per fine-tuning generation"),
        ("finetune_episodes", "episodes per network per generation (the same seeds)"),
        ("validate_every", "generations between two validations of CMA-ES's mean"),
    ):
        group.add_argument(FLAGS[name], type=int, default=getattr(DEFAULTS, name),
                           help=f"{text} (default: {getattr(DEFAULTS, name)})")  # fmt: skip
    for name, text in (
        ("mixture", "round r lets the oracle drive a fraction mixture**r of its episodes"),
        ("temperature", "steps of the oracle's cost estimate that make a preference sharp"),
        ("learning_rate", "Adam's step size"),
        ("weight_decay", "Adam's weight decay"),
        ("finetune_sigma", "CMA-ES's initial step size round the imitated weights"),
    ):
        group.add_argument(FLAGS[name], type=float, default=getattr(DEFAULTS, name),
                           help=f"{text} (default: {getattr(DEFAULTS, name):g})")  # fmt: skip
    group.add_argument(
        "--hidden",
        default=",".join(map(str, DEFAULTS.hidden)),
        metavar="W1,W2",
        help="hidden layer widths, comma-separated (default: "
        + ",".join(map(str, DEFAULTS.hidden))
        + ")",
    )
    group.add_argument(
        "--workers", type=int, default=1, help="processes for the rollouts (default: 1)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder of the run (default: runs/distill-[READING-]noise-X-seed-S); " + OUT_RULE,
    )
    parser.add_argument(
        "--install",
        type=Path,
        default=None,
        metavar="DIR",
        help="at the end, copy the network, its curve and its record to "
        "DIR/learned-[READING-]noise-X.{pt,csv,json} (policies/trained ships them; "
        "--policy learned:X loads them); " + OUT_RULE + " (default: none, the network "
        "stays in --out)",
    )
    parser.add_argument("--resume", action="store_true", help="continue a stopped run in --out")
    parser.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    parser.add_argument("--no-figure", action="store_true", help="no curve.png")
    parser.add_argument("--no-progress", action="store_true", help="no progress lines")
    return parser


def _hidden(text: str) -> tuple[int, ...]:
    try:
        widths = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise UsageError(f"--hidden: expected widths like 64,64, got {text!r}") from None
    return widths


def default_out(scenario: Any, config: DistillConfig) -> Path:
    model = scenario.model.noise_model
    reading = "" if model == "displacement" else f"{model}-"
    return Path("runs") / f"distill-{reading}noise-{scenario.actuation_noise!r}-seed-{config.seed}"


def installed_stem(scenario: Any) -> str:
    """``learned-[READING-]noise-X``: the name ``--policy learned:X`` (or, for a reading
    other than displacement, ``learned:READING-X``) finds in policies/trained."""
    model = scenario.model.noise_model
    reading = "" if model == "displacement" else f"{model}-"
    return f"learned-{reading}noise-{scenario.actuation_noise!r}"


def run_command(args: argparse.Namespace) -> int:
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite: continue the run, or replace it; not both")
    scenario = scenario_from_args(args)
    if args.install is not None:
        check_out(args.install, "--install")
    config = DistillConfig(
        teacher=args.teacher,
        rounds=args.rounds,
        episodes=args.episodes,
        label_every=args.label_every,
        mixture=args.mixture,
        temperature=args.temperature,
        hidden=_hidden(args.hidden),
        epochs=args.epochs,
        batch_size=args.batch_size,
        learning_rate=args.learning_rate,
        weight_decay=args.weight_decay,
        validation_episodes=args.validation_episodes,
        finetune_generations=args.finetune_generations,
        finetune_population=args.finetune_population,
        finetune_episodes=args.finetune_episodes,
        finetune_sigma=args.finetune_sigma,
        validate_every=args.validate_every,
        seed=args.seed,
        workers=args.workers,
    ).checked()
    check_workers(config.workers)
    check_cost(config, scenario)
    out = args.out if args.out is not None else default_out(scenario, config)
    with claimed_out(out, default=args.out is None, prog="evolve-distill"):
        settings = {"scenario": scenario.to_dict(), "config": config_dict(config)}
        store = RoundStore(out)
        held = (out / "settings.json").is_file() or store.finished()
        if held and not (args.resume or args.overwrite):
            done = "a run" if (out / "distill.json").is_file() else "an unfinished run"
            raise UsageError(
                f"--out {out}: already holds {done}; continue it with --resume, replace it "
                "with --overwrite, or choose another --out"
            )
        if args.overwrite:
            for name in (*FILES, "settings.json"):
                (out / name).unlink(missing_ok=True)
            shutil.rmtree(store.rounds, ignore_errors=True)
        elif args.resume and held:
            try:
                before = json.loads((out / "settings.json").read_text())
            except (OSError, ValueError):
                raise UsageError(
                    f"--resume: {out / 'settings.json'} is missing or unreadable"
                ) from None
            if before != settings:
                raise UsageError(f"--resume: {out} holds a run of other settings")
        write_text_atomic(
            out / "settings.json",
            json.dumps(settings, indent=1, sort_keys=True, allow_nan=False) + "\n",
        )
        return _run(args, scenario, config, store, out)


def _run(args: argparse.Namespace, scenario: Any, config: DistillConfig, store: RoundStore,
         out: Path) -> int:  # fmt: skip
    terminal = stderr_is_terminal() and not args.no_progress
    start = time.perf_counter()
    earlier = earlier_invocations(out)
    this = {
        "command": " ".join(["evolve-distill", *sys.argv[1:]]),
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "seconds": 0.0,
    }

    def record() -> list[dict[str, Any]]:
        this["seconds"] = round(time.perf_counter() - start, 1)
        rows = [*earlier, this]
        write_text_atomic(out / INVOCATIONS, json.dumps(rows, indent=1, allow_nan=False) + "\n")
        return rows

    bar = None
    if terminal:
        from tqdm import tqdm

        total = config.rounds + 1 + -(-config.finetune_generations // config.validate_every)
        bar = tqdm(total=total, desc="evolve-distill", file=sys.stderr, leave=False)

    def on_round(row: dict[str, Any]) -> None:
        record()
        if row["stage"] == "imitation":
            head = f"round {row['round']}: {row['labels']} labels, agreement {row['agreement']:.3f}"
        else:
            head = f"generation {row['generation']}: fitness {row['fitness_mean']:.3f}"
        line = (
            f"{head}, validation success {row['validation_success']:.2f}, "
            f"median {row['validation_median_steps']:.0f} steps"
        )
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(line.split(": ", 1)[1][:60])
        elif not args.no_progress:
            sys.stderr.write(f"evolve-distill: {line} ({time.perf_counter() - start:.0f} s)\n")

    with make_backend(config.workers) as backend:
        result = distill(scenario, config, store, backend, on_round=on_round)
    if bar is not None:
        bar.close()
    from policies.learned import save_learned

    assert result.params is not None
    chosen = result.curve[result.best_round]
    metadata = {
        "trained_by": "evolve-distill",
        "scenario": scenario.name,
        "actuation_noise": scenario.actuation_noise,
        "perception_noise": scenario.perception_noise,
        "noise_model": scenario.model.noise_model,
        "round": result.curve[result.best_round]["round"],
        "stage": result.curve[result.best_round]["stage"],
        "validation": {
            k: chosen[k]
            for k in ("validation_success", "validation_median_steps", "validation_efficiency")
        },
        "teacher": config.teacher,
        "n_dogs": scenario.n_dogs,
    }
    save_learned(out / "learned.pt", result.params, result.widths, metadata)
    write_curve(out / "curve.csv", result.curve)
    if not args.no_figure:
        _figure(out / "curve.png", result.curve, scenario)
    summary = {
        "command": " ".join(["evolve-distill", *sys.argv[1:]]),
        "settings": json.loads((out / "settings.json").read_text()),
        "curve": [{k: v for k, v in row.items() if k != "params"} for row in result.curve],
        "best_round": result.best_round,
    }
    invocations = record()
    summary["seconds"] = round(sum(float(r["seconds"]) for r in invocations), 1)
    summary["invocations"] = invocations
    write_text_atomic(out / "distill.json", json.dumps(summary, indent=1, allow_nan=False) + "\n")
    print(
        f"wrote {out / 'learned.pt'}: {chosen['stage']} round {chosen['round']}, validation "
        "success "
        f"{chosen['validation_success']:.2f}, median {chosen['validation_median_steps']:.0f} "
        f"steps ({len(result.curve)} rounds)"
    )
    if args.install is not None:
        args.install.mkdir(exist_ok=True)
        stem = installed_stem(scenario)
        write_files_atomic(
            {
                args.install / f"{stem}.{suffix}": (out / name).read_bytes()
                for suffix, name in (("pt", "learned.pt"), ("csv", "curve.csv"),
                                     ("json", "distill.json"))
            }
        )  # fmt: skip
        print(f"installed {args.install / stem}.pt, .csv, .json")
    return 0


def _figure(path: Path, curve: list[dict[str, Any]], scenario: Any) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from shepherd2d.fileio import write_bytes_atomic

    rounds = [row["round"] for row in curve]
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.4))
    left.plot(rounds, [row["validation_success"] for row in curve], marker="o")
    left.set(xlabel="round", ylabel="validation success", ylim=(0, 1.02))
    right.plot(rounds, [row["validation_median_steps"] for row in curve], marker="o")
    right.set(xlabel="round", ylabel="validation median steps")
    fig.suptitle(
        f"evolve-distill, {scenario.name}, actuation noise {scenario.actuation_noise:g} "
        f"({scenario.model.noise_model})",
        fontsize=10,
    )
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    write_bytes_atomic(path, buffer.getvalue())


def main(argv: list[str] | None = None) -> int:
    return command_main(
        argv,
        build_parser(),
        run_command,
        flags=FLAGS,
        hint=" (continue with --resume)",
    )
