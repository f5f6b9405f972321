"""``python -m shepherd2d bench``: the benchmark's options, and which of its sections run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ...fileio import OutputError, check_writable_file
from ..common import UsageError
from .physics_io import compare_io_paths
from .plot import plot_scaling
from .report import format_index_report, format_io_report, format_report
from .spatial_index import compare_spatial_index
from .suite import run_bench, run_vector

ONLY = "(default: the whole benchmark, without --io and --index)"
"""How the options that run one section alone show their default."""


DESCRIPTION = (
    "Measure the simulation's speed: env-steps per second of one episode and of a batch, "
    "the cost per env-step as the flock grows, a batched step broken into its stages, "
    "snapshots, the lookahead oracle, obstacles, the vector env, teams and drawing; or, "
    "with one of --io, --index or --vector, that section alone."
)
SECTIONS = ("--io", "--index", "--vector")
"""The options that run one section alone: at most one of them."""


def add_parser(sub: Any) -> None:
    be = sub.add_parser(
        "bench",
        help="simulation speed (env-steps/s, cost per env-step)",
        description=DESCRIPTION,
    )
    be.add_argument(
        "--json", action="store_true", help="print the report as JSON (default: as text)"
    )
    be.add_argument(
        "--quick",
        action="store_true",
        help="shorter runs, noisier figures (default: the full runs)",
    )
    be.add_argument(
        "--plot",
        type=Path,
        metavar="PNG",
        help="also draw the cost per step against N (log-log, with the linear reference; "
        "the whole benchmark only, not with --io, --index or --vector) (default: no plot)",
    )
    be.add_argument(
        "--io",
        action="store_true",
        help=f"only compare the compiled physics step, its Python loop and the public pymunk "
        f"API {ONLY}",
    )
    be.add_argument(
        "--index",
        action="store_true",
        help=f"only compare pymunk's tree and spatial hash on 10,000 sheep {ONLY}",
    )
    be.add_argument(
        "--vector",
        action="store_true",
        help=f"only the vector env against SyncVectorEnv (K = 64) and the team costs {ONLY}",
    )
    be.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    chosen = [flag for flag in SECTIONS if getattr(args, flag.removeprefix("--"))]
    if len(chosen) > 1:
        raise UsageError(f"{' and '.join(chosen)}: each runs one section alone; choose one")
    if chosen and args.plot is not None:
        raise UsageError(
            f"--plot and {chosen[0]}: the plot is of the whole benchmark's flock sizes, which "
            f"{chosen[0]} does not run; choose one"
        )
    if args.plot is not None:  # every output is checked before anything runs
        if args.plot.suffix != ".png":
            raise OutputError(f"{args.plot}: --plot must name a .png file")
        check_writable_file(args.plot)
    if args.index:
        index = compare_spatial_index(repeats=1 if args.quick else 3)
        print(
            json.dumps(index, indent=1, allow_nan=False)
            if args.json
            else format_index_report(index)
        )
        return 0
    if args.vector:
        report = run_vector(quick=args.quick)
        print(json.dumps(report, indent=1, allow_nan=False) if args.json else format_report(report))
        return 0
    if args.io:
        io_report = compare_io_paths(repeats=2 if args.quick else 7)
        print(
            json.dumps(io_report, indent=1, allow_nan=False)
            if args.json
            else format_io_report(io_report)
        )
        return 0
    report = run_bench(quick=args.quick)
    if args.json:
        print(json.dumps(report, indent=1, allow_nan=False))
    else:
        print(format_report(report))
    if args.plot is not None:
        plot_scaling(report, args.plot)
    return 0
