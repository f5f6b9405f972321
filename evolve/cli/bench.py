"""``evolve-bench`` (``python -m evolve.bench``): the speed of evolution.

Runs a small GA (:func:`evolve.study.bench.bench_evolve`, no files written) and prints
one line -- episodes, settings, workers, wall time, evaluations (episodes) per second and
env-steps per second -- or with ``--json`` the whole report.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

from shepherd2d.cli.common import OneLineParser

from ..core.backends import WORKERS_PER_CORE
from ..study.bench import bench_evolve, format_bench
from .common import BACKEND_FLAGS, HelpFormatter, command_main


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evolve-bench`` (``python -m evolve.bench``)."""
    parser = OneLineParser(
        prog="evolve-bench",
        description="Speed of evolution: episodes evaluated per second and the wall time of "
        "a small GA run (also `python -m evolve.bench`).",
        formatter_class=HelpFormatter,
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="population 8, 2 generations, 4 episodes, 500 steps (default: population 20, "
        "3 generations, 10 episodes, 2000 steps)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help=f"processes (default: all cores; 1 = in this process; at most "
        f"{WORKERS_PER_CORE} per core)",
    )
    parser.add_argument("--json", action="store_true", help="print the whole report as JSON")
    return parser


def run_command(args: argparse.Namespace) -> int:
    """The benchmark the options describe; the exit status."""
    from ..core.backends import check_workers

    check_workers(args.workers)  # a bad count: one line, no process started
    report = bench_evolve(quick=args.quick, workers=args.workers)
    print(json.dumps(report, indent=1, allow_nan=False) if args.json else format_bench(report))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evolve-bench`` with ``argv`` (default: the process's arguments); the exit
    status."""
    return command_main(argv, build_parser(), run_command, flags=BACKEND_FLAGS)
