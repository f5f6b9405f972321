"""``python -m shepherd2d calibrate``: a policy's success and steps against actuation noise.

``--fit-gain G1,G2,...`` chooses the gain of the ``calibrated`` reading (docs/MODEL.md, "The
calibrated reading"): each gain's success curve over Act = 0, 0.1, ..., 1 is compared with
the straight line from the noise-free success down to zero at Act = 1, and the gain whose
curve lies closest (least sum of squares) is the one reported.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from ..fileio import OutputError, atomic_path, check_writable_file
from ..metrics import summarise
from ..params import NOISE_MODELS, RANGES, Range, shown
from ..scenario import body_steps
from .common import (
    UsageError,
    add_scenario_args,
    check_budget,
    episode_count,
    number_text_reader,
    policy_forms,
    progress_bar,
    scenario_from_args,
    scenario_values,
    seed_value,
)

GAINS = Range(0.0, RANGES["calibrated_gain"].high, low_open=True)
"""Valid ``--fit-gain`` values: ``calibrated_gain``'s model range, but 0 (which would be the
noise-free curve again)."""

EPILOG = """Each line gives the reading of the noise (or the gain, with --fit-gain), the
actuation noise level, the share of successful episodes and the median steps over
all episodes.

Choosing a gain (--fit-gain): each gain's success curve over the actuation noise
levels 0, 0.1, ..., 1 is compared with the straight line from its noise-free
success down to zero at actuation noise 1, and the gain whose curve lies closest
(least sum of squares) is chosen (docs/MODEL.md, "The calibrated reading")."""
"""What ``calibrate`` prints, and how ``--fit-gain`` chooses."""


def add_parser(sub: Any) -> None:
    ca = sub.add_parser(
        "calibrate",
        help="success and steps against actuation noise 0..1",
        description="Run a policy at every actuation noise level 0, 0.1, ..., 1 (so it takes "
        "no --noise), once per reading of the noise, and print its success and median steps "
        "at each level.",
        epilog=EPILOG,
    )
    # --noise and --noise-model: calibrate sets both per run, so they are not shown, and
    # cmd_calibrate refuses them saying why
    add_scenario_args(ca, hidden={"--noise", "--noise-model"})
    ca.add_argument("--policy", default="strombom", help=f"the dogs' policy: {policy_forms()}")
    ca.add_argument(
        "--noise-models",
        default=None,
        metavar="A,B",
        help="readings of the actuation noise to calibrate, comma-separated, from "
        f"{', '.join(NOISE_MODELS)} (default: displacement,literal)",
    )
    ca.add_argument(
        "--fit-gain",
        default=None,
        metavar="G1,G2,...",
        help="run the 'calibrated' reading at each of these gains, each in (0, 1], and report "
        "the one whose success falls closest to a straight line from its noise-free level "
        "to 0 at actuation noise 1 (default: no fit)",
    )
    ca.add_argument("--episodes", type=episode_count, default=30, help="episodes per noise level")
    ca.add_argument(
        "--seed", type=seed_value, default=0, help="seed of the first episode, a whole number >= 0"
    )
    ca.add_argument("--json", action="store_true", help="print the rows as one JSON list instead")
    ca.add_argument(
        "--plot",
        type=Path,
        default=None,
        metavar="FILE.png",
        help="also draw the curves to this PNG file (default: none)",
    )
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
    if args.noise_model is not None:
        raise UsageError(
            "--noise-model: calibrate runs every reading of --noise-models itself; give the "
            "readings there"
        )
    if args.fit_gain is not None and any(
        s.partition("=")[0] == "calibrated_gain" for s in args.set
    ):
        raise UsageError(
            "--fit-gain and --set calibrated_gain: --fit-gain runs its own gains; choose one"
        )
    if args.plot is not None:  # every output is checked before anything runs
        if args.plot.suffix != ".png":
            raise OutputError(f"{args.plot}: --plot must name a .png file")
        check_writable_file(args.plot)
    gains: list[float | None] = [None]
    if args.fit_gain is not None:
        if args.noise_models not in (None, "calibrated"):
            raise UsageError("--fit-gain: fits the 'calibrated' reading only; drop --noise-models")
        gains = list(parse_gains(args.fit_gain))
        models = ["calibrated"]
    else:
        models = (args.noise_models or "displacement,literal").split(",")
    for model in models:
        if model not in NOISE_MODELS:
            raise UsageError(
                f"--noise-models: unknown model {model!r} (known: {', '.join(NOISE_MODELS)})"
            )
    if len(set(models)) != len(models):
        raise UsageError(f"--noise-models: repeated model in {args.noise_models!r}")
    base = scenario_from_args(args)
    levels = [round(0.1 * i, 1) for i in range(11)]
    runs = len(models) * len(gains) * len(levels)
    check_budget(
        (args.episodes, base),
        runs * body_steps(args.episodes, base.max_steps, base.n_sheep, base.n_dogs),
        batch_flags=f"--episodes {args.episodes}",
        work_flags=f"--episodes {args.episodes} at {runs} noise levels x readings x gains "
        f"{scenario_values(base)}",
    )
    policy = get_policy(args.policy)
    seeds = list(range(args.seed, args.seed + args.episodes))
    rows = []
    total = len(models) * len(levels) * len(gains)
    bar = progress_bar(total, enabled=not args.no_progress, desc="calibrate")
    bar.unit = "level"
    for model in models:
        for gain in gains:
            extra = {} if gain is None else {"calibrated_gain": gain}
            m = dataclasses.replace(base.model, noise_model=model, **extra)
            for level in levels:
                scenario = base.replace(actuation_noise=level, model=m)
                s = summarise(run_episodes(scenario, policy, seeds)[0])
                bar.update(1)
                label = model if gain is None else f"gain {gain:g}"
                rows.append({"noise_model": model, **extra, "noise": level, **s})
                if not args.json:
                    print(
                        f"{label:>12} {level:>4.1f} success {s['success_rate']:>5.0%} "
                        f"median steps {s['median_steps']:>6.0f}",
                        flush=True,
                    )
    bar.close()
    fit = None
    if args.fit_gain is not None:
        curves = {
            g: [r["success_rate"] for r in rows if r["calibrated_gain"] == g]
            for g in gains
            if g is not None
        }
        best, distances = choose_gain(levels, curves)
        fit = {"chosen_gain": best, "distance": distances}
        if not args.json:
            for g, d in distances.items():
                print(f"gain {g:g}: sum of squares from the line {d:.4f}")
            print(f"chosen gain {best:g}")
    if args.plot is not None:
        _plot_calibration(
            rows, args.plot, f"{policy.name} in {base.name}, {args.episodes} episodes per level"
        )
    if args.json:
        print(
            json.dumps(
                rows if fit is None else {"rows": rows, "fit": fit}, indent=1, allow_nan=False
            )
        )
    return 0


def parse_gains(text: str) -> tuple[float, ...]:
    """``--fit-gain``'s comma list: distinct gains, each in (0, 1]."""
    read = number_text_reader(GAINS, whole=False)
    gains = []
    for part in text.split(","):
        try:
            gains.append(read(part))
        except argparse.ArgumentTypeError as exc:  # NaN and infinities lie in no range
            raise UsageError(f"--fit-gain: every gain {exc}") from None
    if len(set(gains)) != len(gains):
        raise UsageError(f"--fit-gain: repeated gain in {shown(text)}")
    return tuple(gains)


def line_distance(levels: list[float], success: list[float]) -> float:
    """Sum of squares between a success curve and the straight line from its noise-free
    value (``levels[0]`` must be 0) down to zero at Act = 1."""
    s0 = success[0]
    return float(sum((s - s0 * (1.0 - a)) ** 2 for a, s in zip(levels, success, strict=True)))


def choose_gain(
    levels: list[float], curves: dict[float, list[float]]
) -> tuple[float, dict[float, float]]:
    """The gain whose curve lies closest to the line (ties: the smaller gain), and every
    gain's distance."""
    distances = {g: line_distance(levels, c) for g, c in curves.items()}
    best = min(distances, key=lambda g: (distances[g], g))
    return best, distances


def _plot_calibration(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(9, 3.4))
    for model in dict.fromkeys((r["noise_model"], r.get("calibrated_gain")) for r in rows):
        mine = [r for r in rows if (r["noise_model"], r.get("calibrated_gain")) == model]
        label = model[0] if model[1] is None else f"calibrated, gain {model[1]:g}"
        levels = [r["noise"] for r in mine]
        ax_s.plot(levels, [100 * r["success_rate"] for r in mine], "o-", label=label)
        ax_t.plot(levels, [r["median_steps"] for r in mine], "o-", label=label)
    ax_s.set(xlabel="actuation noise level", ylabel="success (%)", ylim=(-3, 103))
    ax_t.set(xlabel="actuation noise level", ylabel="median steps")
    ax_s.legend(title="noise reading")
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
