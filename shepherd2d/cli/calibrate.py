"""``python -m shepherd2d calibrate``: a policy's success and steps against actuation noise."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from ..fileio import OutputError, atomic_path, check_writable_file
from ..metrics import summarise
from ..params import NOISE_MODELS
from .common import (
    UsageError,
    add_scenario_args,
    episode_count,
    progress_bar,
    scenario_from_args,
    seed_value,
)


def add_parser(sub: Any) -> None:
    ca = sub.add_parser("calibrate", help="success and steps against actuation noise 0..1")
    add_scenario_args(ca)
    ca.add_argument(
        "--policy",
        default="strombom",
        help="strombom (default), cadsheep, drive, collect, rest or nn:PATH",
    )
    ca.add_argument(
        "--noise-models",
        default="displacement,literal",
        metavar="A,B",
        help=f"readings of Eqs. 15-16 to calibrate, comma-separated ({', '.join(NOISE_MODELS)})",
    )
    ca.add_argument(
        "--episodes", type=episode_count, default=30, help="episodes per level (default 30)"
    )
    ca.add_argument("--seed", type=seed_value, default=0, help="first seed (>= 0, default 0)")
    ca.add_argument("--json", action="store_true", help="print the rows as one JSON list")
    ca.add_argument("--plot", type=Path, default=None, help="also draw the curves to a PNG")
    ca.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    ca.set_defaults(func=cmd_calibrate)


def cmd_calibrate(args: argparse.Namespace) -> int:
    from policies import get_policy

    from ..runner import run_episodes

    if args.noise is not None:
        raise UsageError(
            "--noise: calibrate runs every actuation noise level 0.0..1.0 itself; "
            "choose the readings with --noise-models"
        )
    if args.plot is not None:  # every output is checked before anything runs
        if args.plot.suffix != ".png":
            raise OutputError(f"{args.plot}: --plot must name a .png file")
        check_writable_file(args.plot)
    models = args.noise_models.split(",")
    for model in models:
        if model not in NOISE_MODELS:
            raise UsageError(
                f"--noise-models: unknown model {model!r} (known: {', '.join(NOISE_MODELS)})"
            )
    base = scenario_from_args(args)
    policy = get_policy(args.policy)
    levels = [round(0.1 * i, 1) for i in range(11)]
    seeds = list(range(args.seed, args.seed + args.episodes))
    rows = []
    bar = progress_bar(len(models) * len(levels), enabled=not args.no_progress, desc="calibrate")
    bar.unit = "level"
    for model in models:
        for level in levels:
            scenario = base.replace(
                actuation_noise=level, model=dataclasses.replace(base.model, noise_model=model)
            )
            s = summarise(run_episodes(scenario, policy, seeds)[0])
            bar.update(1)
            rows.append({"noise_model": model, "noise": level, **s})
            if not args.json:
                print(
                    f"{model:>12} {level:>4.1f} success {s['success_rate']:>5.0%} "
                    f"median steps {s['median_steps']:>6.0f}",
                    flush=True,
                )
    bar.close()
    if args.plot is not None:
        _plot_calibration(
            rows, args.plot, f"{policy.name} in {base.name}, {args.episodes} episodes per level"
        )
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0


def _plot_calibration(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(9, 3.4))
    for model in dict.fromkeys(r["noise_model"] for r in rows):
        mine = [r for r in rows if r["noise_model"] == model]
        levels = [r["noise"] for r in mine]
        ax_s.plot(levels, [100 * r["success_rate"] for r in mine], "o-", label=model)
        ax_t.plot(levels, [r["median_steps"] for r in mine], "o-", label=model)
    ax_s.set(xlabel="actuation noise level", ylabel="success (%)", ylim=(-3, 103))
    ax_t.set(xlabel="actuation noise level", ylabel="median steps")
    ax_s.legend(title="noise reading")
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
