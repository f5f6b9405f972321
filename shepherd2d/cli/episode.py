"""``python -m shepherd2d episode``: K seeded episodes, batched, and their metrics."""

from __future__ import annotations

import argparse
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..fileio import OutputError, check_writable_file, write_bytes_atomic
from ..metrics import STALL_DISTANCE, STALLED_EPISODE_STEPS, EpisodeMetrics, summarise
from ..scenario import body_steps
from .common import (
    add_scenario_args,
    check_budget,
    episode_count,
    policy_forms,
    policy_load,
    progress_bar,
    scenario_from_args,
    scenario_values,
    seed_value,
)

EPILOG = f"""The table has one row per episode:
  seed         the episode's seed
  success      yes if every sheep was inside the goal radius before the step
               budget ran out
  steps        steps taken (the step of success, or the whole budget)
  gcm->goal    distance (m) from the flock's global centre of mass (GCM) to
               the goal at the end
  sheep->goal  mean distance (m) from each sheep to the goal at the end
  drive, collect, rest
               steps a dog spent in each behaviour (with several dogs: summed
               over the dogs)
  switch       behaviour changes from one step to the next (summed over dogs)
  dog path     distance (m) the dogs travelled
  stalled      steps in which no dog and not the centre of mass moved more
               than {STALL_DISTANCE:g} m
  bound        kinematic lower bound on the steps the episode's start needs:
               a sheep's way to the goal region at the sheep's step length plus
               the nearest dog's way to within r_s of it at the dog's, for the
               sheep where that is longest (the farthest one, in open ground)
               (docs/MODEL.md, "Kinematic bound and herding efficiency")

The first line names the scenario, N (the number of sheep), the noise levels
with the reading of the actuation noise in brackets, and the policy. The last
line gives the share of successful episodes, the median steps over all and over
the successful episodes, the share of dog-steps spent resting, the number of
stalled episodes (more than {STALLED_EPISODE_STEPS} stalled steps: a deadlock), and the herding
efficiency: the median over episodes of bound / steps, a failure counted at the
whole budget (1 would be herding at the kinematic limit).
--json prints all of these per episode and per dog, the summary and the
configuration as one JSON object."""
"""Spells out the table's column names, which are kept short to fit a terminal."""


def add_parser(sub: Any) -> None:
    ep = sub.add_parser(
        "episode",
        help="run seeded episodes (batched in one world) and print their metrics",
        description="Run K episodes of one scenario and policy with the seeds SEED, "
        "SEED+1, ..., SEED+K-1, advanced together in one world, and print a row of metrics "
        "per episode and a summary.",
        epilog=EPILOG,
    )
    add_scenario_args(ep)
    ep.add_argument("--policy", default="strombom", help=f"the dogs' policy: {policy_forms()}")
    ep.add_argument(
        "--seed", type=seed_value, default=0, help="seed of the first episode, a whole number >= 0"
    )
    ep.add_argument(
        "--episodes",
        type=episode_count,
        default=1,
        help="number of episodes K (seeds SEED..SEED+K-1)",
    )
    ep.add_argument(
        "--json", action="store_true", help="print one JSON object instead of the table"
    )
    ep.add_argument(
        "--trace",
        type=Path,
        default=None,
        metavar="FILE.npz",
        help="write the positions and behaviours of the first episode to this .npz file "
        "(default: none)",
    )
    ep.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    ep.set_defaults(func=cmd_episode)


def _table(metrics: Sequence[EpisodeMetrics]) -> str:
    head = (
        f"{'seed':>6} {'success':>7} {'steps':>6} {'gcm->goal':>9} {'sheep->goal':>11} "
        f"{'drive':>6} {'collect':>7} {'rest':>6} {'switch':>6} {'dog path':>9} {'stalled':>7}"
        f" {'bound':>5}"
    )
    lines = [head]
    for m in metrics:
        lines.append(
            f"{m.seed:>6} {('yes' if m.success else 'no'):>7} {m.steps:>6} "
            f"{m.final_gcm_goal:>9.1f} {m.mean_sheep_goal:>11.1f} {m.drive:>6} "
            f"{m.collect:>7} {m.rest:>6} {m.switches:>6} {m.dog_path:>9.1f} {m.stalled_steps:>7}"
            f" {'-' if m.bound_steps is None else m.bound_steps:>5}"
        )
    return "\n".join(lines)


def _summary_line(summary: dict[str, Any]) -> str:
    med, eff = summary["median_steps_success"], summary["efficiency"]
    return (
        f"success {summary['success_rate']:.0%} of {summary['episodes']}, median steps "
        f"{summary['median_steps']:.0f} (successful: "
        f"{'-' if med is None else f'{med:.0f}'}), rest {summary['rest_frequency']:.1%}, "
        f"stalled episodes {summary['stalled_episodes']}"
        f", efficiency {'-' if eff is None else f'{eff:.3f}'}"
    )


def cmd_episode(args: argparse.Namespace) -> int:
    from policies import get_policy

    from ..runner import run_world
    from ..world import World

    if args.trace is not None:  # every output is checked before anything runs
        if args.trace.suffix != ".npz":
            raise OutputError(f"{args.trace}: --trace must name a .npz file")
        check_writable_file(args.trace)
    scenario = scenario_from_args(args)
    policy = get_policy(args.policy)
    load = policy_load(args.policy, policy, args.episodes, scenario)
    check_budget(
        (args.episodes, scenario),
        round(body_steps(args.episodes, scenario.max_steps, scenario.n_sheep, scenario.n_dogs)
              * load),
        batch_flags=f"--episodes {args.episodes}",
        work_flags=f"--episodes {args.episodes} {scenario_values(scenario)} "
        f"--policy {args.policy}",
    )  # fmt: skip
    seeds = list(range(args.seed, args.seed + args.episodes))
    world = World(scenario, seeds)
    with progress_bar(scenario.max_steps, enabled=not args.no_progress, desc="episode") as bar:
        trace = run_world(
            world,
            policy,
            trace_episode=0 if args.trace is not None else None,
            on_step=lambda w: bar.update(w.t - bar.n),
        )
    metrics = world.metrics()
    if trace is not None:
        buffer = io.BytesIO()
        np.savez_compressed(buffer, sheep=trace.sheep, dog=trace.dog, behaviour=trace.behaviour)
        write_bytes_atomic(args.trace, buffer.getvalue())
    summary = summarise(metrics, scenario.max_steps)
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
                allow_nan=False,
            )
        )
    else:
        print(
            f"{scenario.name}: N={scenario.n_sheep}, actuation noise "
            f"{scenario.actuation_noise} ({scenario.model.noise_model}), perception noise "
            f"{scenario.perception_noise}, policy {policy.name}"
            + (f", {scenario.n_dogs} dogs" if scenario.n_dogs > 1 else "")
        )
        print(_table(metrics))
        if scenario.n_dogs > 1:
            print(
                f"(drive, collect, rest, switch, dog path: totals over the {scenario.n_dogs} "
                "dogs; --json lists them per dog)"
            )
        print(_summary_line(summary))
    return 0
