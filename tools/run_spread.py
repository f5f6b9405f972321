"""Is a study run below 0.8 x its level's best in truth, or by the noise of its held-out episodes?

    python tools/run_spread.py results/studies/protocol-v2-2026-12-21 --noise-levels 0.8,0.9,1.0 \\
        --episodes 300 --out results/diagnostics/spread-v2-2026-12-21 --workers 2

A sweep scores every run's network on the same 100 held-out seeds and calls a run
``below_best`` when its success is under 0.8 x the level's best run (runs.csv).  The best
of ten such measurements is the largest of ten noisy numbers, so identical networks can
fail that test.  This tool runs every run's network of the given levels on ``--episodes``
fresh seeds (from 8*10^9, used by no other measurement), all runs on the same seeds, and
writes for each level:

- ``spread.csv``: per run, the sweep's held-out success and the fresh success with its
  binomial standard error;
- ``criterion.csv``: per level and held-out size n, the probability that every run is
  >= 0.8 x the best when each run is measured on n seeds drawn (with replacement, the same
  draw for every run, as the sweep's common seeds are) from the fresh episodes, over
  ``--draws`` draws; and the same ratio on all fresh episodes.

Both are written to a temporary file and renamed; ``spread.json`` keeps the command.  Bad
input: one line on stderr naming the argument or file, exit 2.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import shlex
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from evolve.cli.common import check_out, claimed_out, run_tool
from evolve.cli.sweep import parse_levels
from evolve.core.backends import check_backend, make_backend
from evolve.study.learners import LadderError, sweep_network
from evolve.study.reliability import fitness_matrix, matrix_problem
from evolve.study.sweep import BELOW_BEST, level_name
from shepherd2d.cli.common import OneLineParser, UsageError
from shepherd2d.fileio import write_text_atomic
from shepherd2d.params import ModelParams
from shepherd2d.scenario import Scenario, load_scenario

SPREAD_BASE = 8 * 10**9
"""First fresh seed: disjoint from training (< 10^9), held-out (10^9 + i), validation
(2*10^9 + i), the re-measurement (5*10^9 + i) and the ranking reliability (6*10^9 + i)."""
SIZES = (100, 200, 400)
"""Held-out sizes whose criterion probability is reported."""


def _fail(message: str) -> None:
    print(f"run_spread: {message}", file=sys.stderr)
    raise SystemExit(2)


def criterion_holds(success: np.ndarray) -> np.ndarray:
    """Per draw (rows of ``(draws, runs)`` success rates): every run >= BELOW_BEST x best."""
    return success.min(axis=-1) >= BELOW_BEST * success.max(axis=-1)


def criterion_probability(outcomes: np.ndarray, n: int, draws: int, seed: int) -> float:
    """P(criterion) when each run is measured on ``n`` episodes drawn from the columns of
    ``outcomes`` (``(runs, episodes)`` of 0/1), the same columns for every run."""
    rng = np.random.Generator(np.random.PCG64(seed))
    cols = rng.integers(0, outcomes.shape[1], size=(draws, n))
    success = outcomes[:, cols].mean(axis=-1).T  # (draws, runs)
    return float(criterion_holds(success).mean())


def min_over_best(success: np.ndarray | list[float]) -> float | str:
    """The worst run's success over the best's; empty (undefined) when every run failed."""
    best = float(np.max(success))
    return round(float(np.min(success)) / best, 4) if best > 0 else ""


def _sweep_settings(folder: Path) -> dict[str, object]:
    path = folder / "sweep.json"
    try:
        data = json.loads(path.read_text())
        config = data["config"]
        return {
            "scenario": str(config["scenario"]),
            "runs": int(config["runs"]),
            "sweep": str(config.get("sweep", "actuation")),
        }
    except (OSError, ValueError, KeyError, TypeError) as exc:
        _fail(f"{path}: not a sweep's settings ({exc})")
    raise AssertionError


def _job_scenario(name: str, recorded: dict[str, object], path: Path) -> Scenario:
    """The scenario a sweep job ran: its preset with the job's noise, flock, budget and
    model; a job whose scenario differs from that in anything else is refused."""
    try:
        scenario = load_scenario(name).replace(
            actuation_noise=recorded["actuation_noise"],
            perception_noise=recorded["perception_noise"],
            max_steps=recorded["max_steps"],
            n_sheep=recorded["n_sheep"],
            model=ModelParams(**recorded["model"]),  # type: ignore[arg-type]
        )
    except (KeyError, TypeError, ValueError) as exc:
        _fail(f"{path}: its scenario cannot be rebuilt ({exc})")
    if scenario.to_dict() != recorded:
        _fail(f"{path}: its scenario is not the preset {name!r} with other noise, flock or budget")
    return scenario


def main(argv: list[str] | None = None) -> int:
    """The measurement, or one stderr line and exit 2 (a closed pipe: quietly 0)."""
    return run_tool("run_spread", lambda: _main(argv))


MAX_DRAW_CELLS = 2 * 10**8
"""Most values one criterion probability draws at once (runs x draws x held-out size,
float64: 400 MB)."""


def _main(argv: list[str] | None) -> int:
    p = OneLineParser(prog="run_spread", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "sweep", type=Path, help="a finished sweep folder (results/studies/protocol-v2-2026-12-21)"
    )
    p.add_argument("--noise-levels", default="0.8,0.9,1.0")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--draws", type=int, default=20000)
    p.add_argument("--out", type=Path, default=Path("runs/spread"))
    p.add_argument("--workers", type=int, default=None)
    args = p.parse_args(argv)
    try:
        levels = parse_levels(args.noise_levels)
    except UsageError as exc:
        _fail(str(exc))
    if not (50 <= args.episodes <= 2000 and 100 <= args.draws <= 10**6):
        _fail("--episodes must lie in [50, 2000] and --draws in [100, 10^6]")
    try:
        check_backend(args.workers, None)
    except ValueError as exc:
        _fail(str(exc))
    check_out(args.out)  # an unusable folder first (/proc/x, a file): one line
    settings = _sweep_settings(args.sweep)
    runs = int(settings["runs"])
    kind = str(settings["sweep"])
    if runs * args.draws * max(SIZES) > MAX_DRAW_CELLS:
        _fail(
            f"--draws {args.draws}: {runs} runs x {args.draws} draws x {max(SIZES)} episodes "
            f"would hold more than {MAX_DRAW_CELLS:.0e} values at once"
        )
    seeds = list(range(SPREAD_BASE, SPREAD_BASE + args.episodes))
    per_level = []
    for level in levels:
        networks, recorded = [], []
        for run in range(runs):
            try:
                networks.append(sweep_network(args.sweep, level, run).params[0])
            except LadderError as exc:
                _fail(str(exc))
            path = args.sweep / "jobs" / "eval" / f"nn-noise-{level_name(level)}-run-{run}.json"
            try:
                job = json.loads(path.read_text())
                episodes = job["result"]["episodes"]
                scenario_dict = job["spec"]["scenario"]
            except (OSError, ValueError, KeyError, TypeError) as exc:
                _fail(f"{path}: not a sweep evaluation ({exc})")
            recorded.append(sum(bool(e["success"]) for e in episodes) / len(episodes))
        scenario = _job_scenario(str(settings["scenario"]), scenario_dict, path)
        per_level.append((level, scenario, networks, recorded))
        _check_sizes(scenario, len(networks), len(seeds), args.workers, len(levels))
    with claimed_out(args.out, prog="run_spread"):
        return _measure(args, argv, levels, per_level, seeds, runs, kind)


def _check_sizes(
    scenario: Scenario, networks: int, seeds: int, workers: int | None, levels: int
) -> None:
    """The largest batch and the whole work, checked before anything runs."""
    problem = matrix_problem(scenario, networks, seeds, workers, levels)
    if problem is not None:
        _fail(f"--episodes {seeds}: {problem}")


def _measure(
    args: argparse.Namespace,
    argv: list[str] | None,
    levels: list[float],
    per_level: list[tuple[float, Scenario, list[np.ndarray], list[float]]],
    seeds: list[int],
    runs: int,
    kind: str,
) -> int:
    """Every fresh measurement and the three files, once everything is checked and
    ``--out`` claimed."""
    label = "perception noise" if kind == "perception" else "noise"
    backend = make_backend(args.workers)
    spread_rows, criterion_rows = [], []
    try:
        for level, scenario, networks, recorded in per_level:
            outcomes = fitness_matrix(scenario, networks, seeds, backend, value="success")
            fresh = outcomes.mean(axis=1)
            for run in range(runs):
                se = math.sqrt(fresh[run] * (1 - fresh[run]) / args.episodes)
                spread_rows.append(
                    {
                        "noise": level,
                        "run": run,
                        "heldout_success": round(recorded[run], 4),
                        "heldout_below_best": int(recorded[run] < BELOW_BEST * max(recorded)),
                        "fresh_success": round(float(fresh[run]), 4),
                        "fresh_se": round(se, 4),
                        "fresh_below_best": int(fresh[run] < BELOW_BEST * fresh.max()),
                    }
                )
            row: dict[str, object] = {
                "noise": level,
                "runs": runs,
                "fresh_episodes": args.episodes,
                "fresh_min_over_best": min_over_best(fresh),
                "heldout_min_over_best": min_over_best(recorded),
            }
            for k, n in enumerate(SIZES):
                row[f"p_criterion_n{n}"] = round(
                    criterion_probability(outcomes, n, args.draws, seed=k), 4
                )
            criterion_rows.append(row)
            print(
                f"{label} {level:g}: fresh success {np.round(np.sort(fresh), 3).tolist()}, "
                f"min/best {row['fresh_min_over_best']}, P(criterion) at n = "
                + ", ".join(f"{n}: {row[f'p_criterion_n{n}']}" for n in SIZES),
                flush=True,
            )
    finally:
        backend.close()
    for name, rows in (("spread.csv", spread_rows), ("criterion.csv", criterion_rows)):
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomic(args.out / name, buf.getvalue())
    command = "python tools/run_spread.py " + shlex.join(sys.argv[1:] if argv is None else argv)
    write_text_atomic(
        args.out / "spread.json",
        json.dumps({"command": command, "seeds": [seeds[0], len(seeds)]}, indent=1, allow_nan=False)
        + "\n",
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
