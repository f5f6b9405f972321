"""The learned dog's targets (issue 27), measured once on held-out seeds: each condition's
policies on the same episodes, success with its Wilson 95 % interval, the median steps
(failures counted at the budget), the two-proportion z of each policy against CAD-SHEEP
and against Strombom, and its median as a fraction of Strombom's.

    python tools/learned_dog_targets.py --out results/experiments/learned-dog-2026-12-24

The conditions (``--conditions``, default all): ``noise-0.0``, ``noise-0.5``, ``noise-1.0``
(debie2021, displacement reading), ``heading-0.5`` (the heading reading),
``perception-0.3`` (perception noise 0.3 beside actuation noise 0.5), ``wall_gap-0.5`` and
``rocks-0.5`` (the shipped obstacle maps, their own step budgets, actuation noise 0.5).
Every condition runs ``--episodes`` seeds from ``--seed`` (default 7·10⁹: a range no
training, validation or test of the project uses); ``--policy NAME=SPEC`` (repeatable;
default strombom, cadsheep, learned) names the policies, ``{noise}`` in a SPEC standing for
the condition's actuation noise (``learned:{noise}`` is the shipped learned dog of that
level).  Writes ``targets.csv`` (a row per condition and policy) and ``targets.json``
(settings, command, the rows) into ``--out`` and prints the table.  Exit status 0, or 2 on
bad arguments (one line).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import shlex
import statistics
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evolve.cli.common import check_out, claimed_out, run_tool
from evolve.core.backends import check_backend, make_backend
from shepherd2d.cli.common import OneLineParser, UsageError, policy_load
from shepherd2d.fileio import write_files_atomic
from shepherd2d.scenario import Scenario, body_steps, load_scenario, work_problem

HELD_OUT = 7_000_000_000
"""First seed of the targets' episodes: beyond every seed range of training (< 10⁹),
the ladder's held-out seeds (10⁹ + i), the GA's and the distillation's validation seeds
(2·10⁹ + i, 2.3·10⁹ + i)."""
DEFAULT_POLICIES = ("strombom=strombom", "cadsheep=cadsheep", "learned=learned:{noise}")


@dataclass(frozen=True)
class Condition:
    """One row group of the table: a scenario and its noise."""

    name: str
    scenario: str
    noise: float
    reading: str = "displacement"
    perception: float = 0.0

    def build(self) -> Scenario:
        base = load_scenario(self.scenario)
        return base.replace(
            actuation_noise=self.noise,
            perception_noise=self.perception,
            model=dataclasses.replace(base.model, noise_model=self.reading),
        )


CONDITIONS = {
    c.name: c
    for c in (
        Condition("noise-0.0", "debie2021", 0.0),
        Condition("noise-0.5", "debie2021", 0.5),
        Condition("noise-1.0", "debie2021", 1.0),
        Condition("heading-0.5", "debie2021", 0.5, reading="heading"),
        Condition("perception-0.3", "debie2021", 0.5, perception=0.3),
        Condition("wall_gap-0.5", "wall_gap", 0.5),
        Condition("rocks-0.5", "rocks", 0.5),
    )
}
COLUMNS = (
    "condition", "policy", "spec", "episodes", "success", "success_low", "success_high",
    "median_steps", "median_steps_success", "z_vs_cadsheep", "z_vs_strombom",
    "median_vs_strombom",
)  # fmt: skip


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson's 95 % interval of a success rate (within [0, 1]: at 0 or n successes the
    rounding of ``centre - half`` would otherwise fall a hair outside)."""
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def two_proportion_z(a: int, n_a: int, b: int, n_b: int) -> float:
    """The pooled two-proportion z of rate a/n_a above b/n_b (0 where both rates are 0 or 1)."""
    pooled = (a + b) / (n_a + n_b)
    spread = math.sqrt(pooled * (1 - pooled) * (1 / n_a + 1 / n_b))
    return 0.0 if spread == 0 else (a / n_a - b / n_b) / spread


def run_cell(job: tuple[Condition, str, str, int, int]) -> dict[str, Any]:
    """One condition and policy over its seeds: per-episode success and steps."""
    import torch

    from policies import get_policy
    from shepherd2d.runner import run_episodes

    torch.set_num_threads(1)
    condition, _, spec, seed, episodes = job
    metrics, _ = run_episodes(condition.build(), get_policy(spec), range(seed, seed + episodes))
    return {"success": [bool(m.success) for m in metrics], "steps": [int(m.steps) for m in metrics]}


def table(jobs: list[tuple[Condition, str, str, int, int]], results: list[dict[str, Any]]
          ) -> list[dict[str, Any]]:  # fmt: skip
    """The rows: each policy's figures and its tests against the condition's baselines."""
    by_cell = {(job[0].name, job[1]): result for job, result in zip(jobs, results, strict=True)}
    rows = []
    for (condition, name, spec, _, n), result in zip(jobs, results, strict=True):
        won = sum(result["success"])
        low, high = wilson(won, n)
        row: dict[str, Any] = {
            "condition": condition.name, "policy": name, "spec": spec, "episodes": n,
            "success": won / n, "success_low": low, "success_high": high,
            "median_steps": float(statistics.median(result["steps"])),
            "median_steps_success": (
                float(statistics.median(s for s, w in zip(result["steps"], result["success"],
                                                          strict=True) if w))
                if won else None
            ),
        }  # fmt: skip
        for base in ("cadsheep", "strombom"):
            other = by_cell.get((condition.name, base))
            row[f"z_vs_{base}"] = (
                None if other is None else
                round(two_proportion_z(won, n, sum(other["success"]), len(other["success"])), 3)
            )  # fmt: skip
        strombom = by_cell.get((condition.name, "strombom"))
        row["median_vs_strombom"] = (
            None if strombom is None
            else round(row["median_steps"] / statistics.median(strombom["steps"]), 3)
        )  # fmt: skip
        rows.append(row)
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    """The table as the docs show it."""

    def num(value: Any, form: str) -> str:
        return "–" if value is None else format(value, form)

    lines = [
        "| condition | policy | success (95 % CI) | median steps | z vs CAD-SHEEP | "
        "z vs Strombom | median / Strombom's |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['condition']} | {r['policy']} | {r['success']:.1%} "
            f"({r['success_low']:.1%}–{r['success_high']:.1%}) | {r['median_steps']:.0f} | "
            f"{num(r['z_vs_cadsheep'], '.2f')} | {num(r['z_vs_strombom'], '.2f')} | "
            f"{num(r['median_vs_strombom'], '.3f')} |"
        )
    return "\n".join(lines)


def _commit() -> str | None:
    try:
        done = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
            cwd=Path(__file__).resolve().parents[1],
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() or None


def _policies(texts: list[str] | None) -> list[tuple[str, str]]:
    out = []
    for text in texts or DEFAULT_POLICIES:
        name, eq, spec = text.partition("=")
        if not eq or not name or not spec:
            raise UsageError(f"--policy: expected NAME=SPEC, got {text!r}")
        out.append((name, spec))
    names = [n for n, _ in out]
    if len(set(names)) != len(names):
        raise UsageError("--policy: a name is given twice")
    return out


def _main(argv: list[str] | None) -> int:
    p = OneLineParser(prog="learned_dog_targets", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True, help="folder of targets.csv/.json")
    p.add_argument("--conditions", default=",".join(CONDITIONS), help="comma list")
    p.add_argument("--policy", action="append", metavar="NAME=SPEC", help="repeatable")
    p.add_argument("--episodes", type=int, default=200, help="seeds per condition, 1..2000")
    p.add_argument("--seed", type=int, default=HELD_OUT, help="first seed")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    args = p.parse_args(argv)
    if not 1 <= args.episodes <= 2000:
        raise UsageError(f"--episodes: must lie in [1, 2000], got {args.episodes}")
    if args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    names = [c.strip() for c in args.conditions.split(",")]
    unknown = [c for c in names if c not in CONDITIONS]
    if unknown or len(set(names)) != len(names):
        raise UsageError(
            f"--conditions: {', '.join(unknown) or 'a condition twice'} (known: "
            f"{', '.join(CONDITIONS)})"
        )
    policies = _policies(args.policy)
    check_backend(args.workers, None)
    check_out(args.out)
    from policies import get_policy

    jobs, work = [], 0.0
    for condition in (CONDITIONS[c] for c in names):
        scenario = condition.build()
        for name, template in policies:
            spec = template.format(noise=repr(condition.noise))
            policy = get_policy(spec)  # every name and file is read before anything runs
            steps = body_steps(args.episodes, scenario.max_steps, scenario.n_sheep,
                               scenario.n_dogs)  # fmt: skip
            work += steps * policy_load(spec, policy, args.episodes, scenario)
            jobs.append((condition, name, spec, args.seed, args.episodes))
    problem = work_problem(round(work))
    if problem is not None:
        raise UsageError(f"--episodes {args.episodes} x {len(jobs)} cells: {problem}")
    with claimed_out(args.out, prog="learned_dog_targets"), make_backend(args.workers) as backend:
        results = backend.map(run_cell, jobs)
        rows = table(jobs, results)
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        record = {
            "command": shlex.join(["python", "tools/learned_dog_targets.py", *(argv or [])]),
            "commit": _commit(),
            "seeds": [args.seed, args.seed + args.episodes - 1],
            "conditions": {c: vars(CONDITIONS[c]) for c in names},
            "policies": dict(policies),
            "rows": rows,
        }
        write_files_atomic(
            {
                args.out / "targets.csv": buffer.getvalue(),
                args.out / "targets.json": json.dumps(record, indent=1, allow_nan=False) + "\n",
            }
        )
    print(markdown(rows))
    return 0


def main(argv: list[str] | None = None) -> int:
    """The measurement, or one stderr line and exit 2 (a closed pipe: quietly 0)."""
    return run_tool("learned_dog_targets", lambda: _main(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    raise SystemExit(main())
