"""Command line: ``python -m shepherd2d episode|render|bench|calibrate``.

Bad input (unknown scenario, impossible parameter, unreadable policy, unwritable
output) prints one line on stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .fileio import OutputError, atomic_path, write_bytes_atomic
from .params import MODEL_FIELDS, NOISE_MODELS
from .scenario import Scenario, ScenarioError, load_scenario
from .world import EpisodeMetrics

EXIT_USAGE = 2


class UsageError(ValueError):
    """Bad input given on the command line."""


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one stderr line and exit status 2."""

    def error(self, message: str) -> None:  # no usage dump
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def add_scenario_args(parser: argparse.ArgumentParser, *, sheep: bool = True) -> None:
    """Options shared by every command that builds a scenario."""
    parser.add_argument(
        "--scenario",
        default="debie2021",
        help="preset (debie2021, strombom2014), shipped example, or TOML file",
    )
    parser.add_argument(
        "--noise",
        type=float,
        default=None,
        help="actuation noise level in [0, 1] (default: the scenario's)",
    )
    parser.add_argument(
        "--perception-noise",
        type=float,
        default=None,
        help="perception noise level in [0, 1] (default: the scenario's)",
    )
    parser.add_argument(
        "--noise-model",
        choices=NOISE_MODELS,
        default=None,
        help="reading of Eqs. 15-16 (default: the scenario's, 'displacement')",
    )
    if sheep:
        parser.add_argument("--sheep", type=int, default=None, help="number of sheep N")
    parser.add_argument("--max-steps", type=int, default=None, help="step budget")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a model parameter, e.g. --set noise_gain=1.5",
    )


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    scenario = load_scenario(args.scenario)
    changes: dict[str, Any] = {}
    if args.noise is not None:
        changes["actuation_noise"] = args.noise
    if args.perception_noise is not None:
        changes["perception_noise"] = args.perception_noise
    if getattr(args, "sheep", None) is not None:
        changes["n_sheep"] = args.sheep
    if args.max_steps is not None:
        changes["max_steps"] = args.max_steps
    model_changes: dict[str, Any] = {}
    if args.noise_model is not None:
        model_changes["noise_model"] = args.noise_model
    for item in args.set:
        name, sep, text = item.partition("=")
        if not sep or name not in MODEL_FIELDS:
            raise ScenarioError(
                "command line", f"--set {item}", "expected FIELD=VALUE with a field of ModelParams"
            )
        model_changes[name] = _parse_model_value(name, text, getattr(scenario.model, name))
    if model_changes:
        try:
            changes["model"] = dataclasses.replace(scenario.model, **model_changes)
        except ValueError as exc:
            raise ScenarioError("command line", "--set", str(exc)) from None
    if not changes:
        return scenario
    try:
        return scenario.replace(**changes)
    except ScenarioError as exc:
        flag = {
            "noise.actuation": "--noise",
            "noise.perception": "--perception-noise",
            "flock.count": "--sheep",
            "episode.max_steps": "--max-steps",
        }.get(exc.field, exc.field)
        raise ScenarioError("command line", flag, exc.message) from None


def _parse_model_value(name: str, text: str, default: Any) -> Any:
    try:
        if isinstance(default, bool):
            if text not in ("true", "false"):
                raise ValueError
            return text == "true"
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
    except ValueError:
        raise ScenarioError(
            "command line", f"--set {name}", f"expected a {type(default).__name__}, got {text!r}"
        ) from None
    return text


def summarise(metrics: Sequence[EpisodeMetrics]) -> dict[str, Any]:
    """Success rate, step statistics and behaviour frequencies over episodes."""
    steps = [m.steps for m in metrics]
    won = [m.steps for m in metrics if m.success]
    decisions = sum(m.drive + m.collect + m.rest for m in metrics) or 1
    return {
        "episodes": len(metrics),
        "success_rate": sum(m.success for m in metrics) / len(metrics),
        "median_steps": float(statistics.median(steps)),
        "mean_steps": float(statistics.fmean(steps)),
        "median_steps_success": float(statistics.median(won)) if won else None,
        "mean_final_gcm_goal": float(statistics.fmean(m.final_gcm_goal for m in metrics)),
        "mean_sheep_goal": float(statistics.fmean(m.mean_sheep_goal for m in metrics)),
        "drive_frequency": sum(m.drive for m in metrics) / decisions,
        "collect_frequency": sum(m.collect for m in metrics) / decisions,
        "rest_frequency": sum(m.rest for m in metrics) / decisions,
        "mean_switches": float(statistics.fmean(m.switches for m in metrics)),
    }


def _table(metrics: Sequence[EpisodeMetrics]) -> str:
    head = (
        f"{'seed':>6} {'success':>7} {'steps':>6} {'gcm->goal':>9} {'sheep->goal':>11} "
        f"{'drive':>6} {'collect':>7} {'rest':>6} {'switch':>6} {'dog path':>9}"
    )
    lines = [head]
    for m in metrics:
        lines.append(
            f"{m.seed:>6} {('yes' if m.success else 'no'):>7} {m.steps:>6} "
            f"{m.final_gcm_goal:>9.1f} {m.mean_sheep_goal:>11.1f} {m.drive:>6} "
            f"{m.collect:>7} {m.rest:>6} {m.switches:>6} {m.dog_path:>9.1f}"
        )
    return "\n".join(lines)


def _summary_line(summary: dict[str, Any]) -> str:
    med = summary["median_steps_success"]
    return (
        f"success {summary['success_rate']:.0%} of {summary['episodes']}, median steps "
        f"{summary['median_steps']:.0f} (successful: "
        f"{'-' if med is None else f'{med:.0f}'}), rest {summary['rest_frequency']:.1%}"
    )


def cmd_episode(args: argparse.Namespace) -> int:
    from policies import get_policy

    from .runner import run_episodes

    scenario = scenario_from_args(args)
    policy = get_policy(args.policy)
    if args.episodes < 1:
        raise UsageError("--episodes: must be at least 1")
    if args.trace is not None and not str(args.trace).endswith(".npz"):
        raise OutputError(f"{args.trace}: --trace must name a .npz file")
    seeds = list(range(args.seed, args.seed + args.episodes))
    metrics, trace = run_episodes(scenario, policy, seeds, trace=args.trace is not None)
    if trace is not None:
        buffer = io.BytesIO()
        np.savez_compressed(buffer, sheep=trace.sheep, dog=trace.dog, behaviour=trace.behaviour)
        write_bytes_atomic(args.trace, buffer.getvalue())
    summary = summarise(metrics)
    if args.json:
        config = {
            "policy": args.policy,
            "seed": args.seed,
            "episodes": args.episodes,
            "scenario": scenario.to_dict(),
        }
        print(
            json.dumps(
                {"episodes": [m.to_dict() for m in metrics], "summary": summary, "config": config},
                indent=1,
            )
        )
    else:
        print(
            f"{scenario.name}: N={scenario.n_sheep}, actuation noise "
            f"{scenario.actuation_noise} ({scenario.model.noise_model}), perception noise "
            f"{scenario.perception_noise}, policy {policy.name}"
        )
        print(_table(metrics))
        print(_summary_line(summary))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench

    report = run_bench(quick=args.quick)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        from .bench import format_report

        print(format_report(report))
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from policies import get_policy

    from .runner import run_episodes

    base = scenario_from_args(args)
    policy = get_policy(args.policy)
    models = args.noise_models.split(",")
    if args.plot is not None and args.plot.suffix != ".png":
        raise OutputError(f"{args.plot}: --plot must name a .png file")
    for model in models:
        if model not in NOISE_MODELS:
            raise UsageError(f"--noise-models: unknown model {model!r}")
    levels = [round(0.1 * i, 1) for i in range(11)]
    seeds = list(range(args.seed, args.seed + args.episodes))
    rows = []
    for model in models:
        for level in levels:
            scenario = base.replace(
                actuation_noise=level, model=dataclasses.replace(base.model, noise_model=model)
            )
            s = summarise(run_episodes(scenario, policy, seeds)[0])
            rows.append({"noise_model": model, "noise": level, **s})
            if not args.json:
                print(
                    f"{model:>12} {level:>4.1f} success {s['success_rate']:>5.0%} "
                    f"median steps {s['median_steps']:>6.0f}",
                    flush=True,
                )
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


def cmd_render(args: argparse.Namespace) -> int:
    from .render import render_command

    return render_command(args)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m shepherd2d", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    ep = sub.add_parser("episode", help="run K seeded episodes (batched) and report metrics")
    add_scenario_args(ep)
    ep.add_argument(
        "--policy", default="strombom", help="strombom, cadsheep, drive, collect, rest or nn:PATH"
    )
    ep.add_argument("--seed", type=int, default=0, help="first seed")
    ep.add_argument("--episodes", type=int, default=1, help="episodes K (seeds S..S+K-1)")
    ep.add_argument("--json", action="store_true", help="print one JSON object")
    ep.add_argument("--trace", type=Path, default=None, help="write the first episode to .npz")
    ep.set_defaults(func=cmd_episode)

    be = sub.add_parser("bench", help="simulation speed (env-steps/s, cost per env-step)")
    be.add_argument("--json", action="store_true")
    be.add_argument("--quick", action="store_true", help="shorter runs (noisier figures)")
    be.set_defaults(func=cmd_bench)

    ca = sub.add_parser("calibrate", help="success and steps against actuation noise 0..1")
    add_scenario_args(ca)
    ca.add_argument("--policy", default="strombom")
    ca.add_argument("--noise-models", default="displacement,literal")
    ca.add_argument("--episodes", type=int, default=30)
    ca.add_argument("--seed", type=int, default=0)
    ca.add_argument("--json", action="store_true")
    ca.add_argument("--plot", type=Path, default=None, help="also draw the curves to a PNG")
    ca.set_defaults(func=cmd_calibrate)

    try:
        from .render import add_render_parser
    except ImportError:  # pragma: no cover - the renderer ships with the package
        pass
    else:
        add_render_parser(sub, cmd_render)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from policies import PolicyError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ScenarioError, PolicyError, OutputError, UsageError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. piped into head
        return 0
