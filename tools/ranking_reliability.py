"""How reliably each selection protocol ranks a real first generation (evolve.study.reliability).

    python tools/ranking_reliability.py --out results/diagnostics/reliability-v1-2026-12-17 \\
        --workers 2

For every noise level and every population (``NAME=ALGORITHM:START:M:SIGMA``: the first
generation a study run of those settings starts with), every network runs the
``--reference`` seeds (from 6*10^9, never used elsewhere) and ``--repeats`` blocks of fresh
seeds after them; each protocol (``E`` plain, ``E/S`` racing over S stages) ranks the
population from each block alone.  Writes ``reliability.csv`` (one row per level,
population and protocol: the mean Spearman rho against the reference with its standard
error, the fraction of the true top half selected, the mean regret of the top
individual, and the episodes a generation costs) and ``reliability.json`` (the command
and settings), each written to a temporary file and renamed.  Bad input: one line on
stderr, exit 2.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import os
import shlex
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evolve.cli.common import check_out, claimed_out, run_tool
from evolve.cli.sweep import parse_levels
from evolve.core.backends import check_backend, make_backend
from evolve.core.config import ALGORITHMS, STARTS, ConfigError, GAConfig, RunConfig
from evolve.core.problem import ENCODINGS, genome_weights
from evolve.core.run import make_searcher
from evolve.study.reliability import fitness_matrix, matrix_problem, reliability
from shepherd2d.cli.common import OneLineParser, UsageError
from shepherd2d.fileio import write_text_atomic
from shepherd2d.scenario import Scenario

RELIABILITY_BASE = 6 * 10**9
"""First seed of the measurement: disjoint from training (< 10^9), held-out (10^9 + i),
validation (2*10^9 + i) and every other study's seeds."""
DEFAULT_POPULATIONS = ("paper=ga:random:20:0.31622776601683794", "seeded=cmaes:strombom:8:0.1")
DEFAULT_PROTOCOLS = ("1", "4", "4/3", "10", "10/3")


def _fail(message: str) -> None:
    print(f"ranking_reliability: {message}", file=sys.stderr)
    raise SystemExit(2)


def _population(text: str) -> tuple[str, dict[str, object]]:
    name, sep, body = text.partition("=")
    parts = body.split(":")
    if not sep or not name or len(parts) != 4:
        _fail(f"--population: expected NAME=ALGORITHM:START:M:SIGMA, got {text!r}")
    algorithm, start, m, sigma = parts
    if algorithm not in ALGORITHMS or start not in STARTS:
        _fail(f"--population {text!r}: algorithm in {ALGORITHMS}, start in {STARTS}")
    try:
        return name, {
            "algorithm": algorithm,
            "start": start,
            "population": int(m),
            "sigma": float(sigma),
        }
    except ValueError:
        _fail(f"--population {text!r}: M must be a whole number and SIGMA a number")
    raise AssertionError


def _protocol(text: str) -> tuple[int, int]:
    e, _, s = text.partition("/")
    try:
        episodes, stages = int(e), int(s or 1)
    except ValueError:
        _fail(f"--protocol: expected E or E/S (whole numbers), got {text!r}")
    if not (1 <= episodes <= 100 and 1 <= stages <= 10):
        _fail(f"--protocol {text!r}: E in [1, 100], S in [1, 10]")
    return episodes, stages


def main(argv: list[str] | None = None) -> int:
    """The measurement, or one stderr line and exit 2 (a closed pipe: quietly 0)."""
    return run_tool("ranking_reliability", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    p = OneLineParser(prog="ranking_reliability", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("runs/reliability"))
    p.add_argument("--noise-levels", default="0,1.0")
    p.add_argument(
        "--population",
        action="append",
        default=None,
        help=f"NAME=ALGORITHM:START:M:SIGMA (repeat; default {DEFAULT_POPULATIONS})",
    )
    p.add_argument(
        "--protocol",
        action="append",
        default=None,
        help=f"E or E/S (repeat; default {DEFAULT_PROTOCOLS})",
    )
    p.add_argument("--reference", type=int, default=100)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="run seed of the first generation")
    p.add_argument("--workers", type=int, default=None)
    args = p.parse_args(argv)
    try:
        levels = parse_levels(args.noise_levels)
    except UsageError as exc:
        _fail(str(exc))
    if not (10 <= args.reference <= 1000 and 2 <= args.repeats <= 100):
        _fail("--reference must lie in [10, 1000] and --repeats in [2, 100]")
    populations = [_population(t) for t in args.population or DEFAULT_POPULATIONS]
    protocols = [_protocol(t) for t in args.protocol or DEFAULT_PROTOCOLS]
    longest = max(e for e, _ in protocols)
    try:
        check_backend(args.workers, None)
    except ValueError as exc:
        _fail(str(exc))
    check_out(args.out)  # an unusable folder (/proc/x, a file) first: one line
    reference_seeds = list(range(RELIABILITY_BASE, RELIABILITY_BASE + args.reference))
    block_base = RELIABILITY_BASE + args.reference
    block_seeds = list(range(block_base, block_base + args.repeats * longest))
    for name, pop in populations:  # every population's settings and sizes, before any run
        try:
            RunConfig(
                scenario=Scenario(),
                ga=GAConfig(
                    population=int(pop["population"]), sigma=float(pop["sigma"]), seed=args.seed
                ),
                algorithm=str(pop["algorithm"]),
                start=str(pop["start"]),
                # only the first generation is drawn: no evolution's budget applies
                generations=1,
                episodes_per_eval=1,
                validation_episodes=0,
                heldout=0,
            )
        except ConfigError as exc:
            _fail(f"--population {name}: {exc}")
        problem = matrix_problem(
            Scenario(),
            int(pop["population"]),
            args.reference + len(block_seeds),
            args.workers,
            len(levels),
        )
        if problem is not None:
            _fail(f"--population {name} (with --reference, --repeats, --protocol): {problem}")
    with claimed_out(args.out, prog="ranking_reliability"):
        return _measure(
            args, argv, levels, populations, protocols, longest, reference_seeds, block_seeds
        )


def _measure(
    args: argparse.Namespace,
    argv: list[str] | None,
    levels: list[float],
    populations: list[tuple[str, dict[str, object]]],
    protocols: list[tuple[int, int]],
    longest: int,
    reference_seeds: list[int],
    block_seeds: list[int],
) -> int:
    """Every matrix and the two files, once everything is checked and ``--out`` claimed."""
    backend = make_backend(args.workers)
    rows = []
    try:
        for level in levels:
            scenario = Scenario(actuation_noise=level)
            for name, pop in populations:
                try:
                    config = RunConfig(
                        scenario=scenario,
                        ga=GAConfig(
                            population=int(pop["population"]),
                            sigma=float(pop["sigma"]),
                            seed=args.seed,
                        ),
                        algorithm=str(pop["algorithm"]),
                        start=str(pop["start"]),
                    )
                except ConfigError as exc:
                    _fail(f"--population {name}: {exc}")
                genomes = make_searcher(config).ask()
                weights = [
                    genome_weights(g, config.ga.sigma, ENCODINGS[config.algorithm]) for g in genomes
                ]
                matrix = fitness_matrix(scenario, weights, reference_seeds + block_seeds, backend)
                reference = matrix[:, : args.reference].mean(axis=1)
                blocks_all = matrix[:, args.reference :]
                for episodes, stages in protocols:
                    proto = dataclasses.replace(
                        config, episodes_per_eval=episodes, racing_stages=stages
                    )
                    plan = proto.racing_plan()
                    blocks = [
                        blocks_all[:, r * longest : r * longest + episodes]
                        for r in range(args.repeats)
                    ]
                    summary = reliability(reference, blocks, plan).summary()
                    cost = sum(
                        survivors * (count - (plan[s - 1][1] if s else 0))
                        for s, (survivors, count) in enumerate(plan)
                    )
                    rows.append(
                        {
                            "noise": level,
                            "population": name,
                            "algorithm": config.algorithm,
                            "start": config.start,
                            "networks": len(weights),
                            "protocol": f"{episodes}" + (f"/{stages}" if len(plan) > 1 else ""),
                            "episodes_per_eval": episodes,
                            "racing_stages": len(plan),
                            "episodes_per_generation": cost,
                            **{k: round(v, 4) for k, v in summary.items()},
                            "blocks": args.repeats,
                        }
                    )
                    print(
                        f"noise {level:g} {name} {rows[-1]['protocol']:>5}: rho "
                        f"{summary['spearman']:.3f} +- {summary['spearman_se']:.3f}, top half "
                        f"{summary['top_half']:.2f}, regret {summary['regret']:.4f}",
                        flush=True,
                    )
    finally:
        backend.close()
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(args.out / "reliability.csv", buf.getvalue())
    command = "python tools/ranking_reliability.py " + shlex.join(
        sys.argv[1:] if argv is None else argv
    )
    write_text_atomic(
        args.out / "reliability.json",
        json.dumps(
            {
                "command": command.strip(),
                "reference_seeds": [reference_seeds[0], len(reference_seeds)],
                "block_seeds": [block_seeds[0], len(block_seeds)],
                "levels": levels,
                "populations": dict(populations),
            },
            indent=1,
            allow_nan=False,
        )
        + "\n",
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
