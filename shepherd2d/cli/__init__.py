"""Command line: ``python -m shepherd2d episode|render|play|bench|calibrate|teams``.

Bad input (unknown scenario, impossible parameter, unreadable policy, unwritable
output) prints one line on stderr and exits with status 2.  This package is the only
part of ``shepherd2d`` that imports ``policies``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..fileio import OutputError
from ..scenario import ScenarioError
from . import bench, calibrate, episode, play, render, teams
from .common import EXIT_INTERRUPTED, EXIT_USAGE, OneLineParser, UsageError

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m shepherd2d", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    episode.add_parser(sub)
    bench.add_parser(sub)
    calibrate.add_parser(sub)
    render.add_parser(sub)
    play.add_parser(sub)
    teams.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from policies import PolicyError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # bad options (already reported in one line) or --help
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        return int(args.func(args))
    except (ScenarioError, PolicyError, OutputError, UsageError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:  # atomic writes leave no partial file behind
        sys.stderr.write("interrupted\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. piped into head
        return 0
