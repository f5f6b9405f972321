"""Command line: ``python -m shepherd2d episode|render|play|bench|calibrate|teams``.

Bad input (unknown scenario, impossible parameter, unreadable policy, unwritable
output) prints one line on stderr and exits with status 2.  So does a write that fails
while the command runs (a full disk, ``> /dev/full``: ``error: stdout: No space left on
device``): the file being written is left as it was (:mod:`shepherd2d.fileio`).  This
package is the only part of ``shepherd2d`` that imports ``policies``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..firstrun import announce

announce()  # before the heavy imports below: a first run says it compiles, at once

from ..fileio import OutputError, describe_os_error, stdout_checked  # noqa: E402
from ..scenario import ScenarioError  # noqa: E402
from . import bench, calibrate, episode, play, render, teams, warmup  # noqa: E402
from .common import (  # noqa: E402
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    CommandParser,
    UsageError,
    forget_unhandled_interrupt,
)

__all__ = ["build_parser", "main"]

DESCRIPTION = (
    "shepherd2d simulates sheepdogs herding a flock of sheep into a goal in a 2D physics "
    "world; its commands run, measure, draw and show episodes of the dogs' policies."
)
EPILOG = (
    "Run python -m shepherd2d COMMAND --help for a command's options. Bad input (an unknown "
    "scenario, an impossible value, an unreadable policy, an unwritable output) prints one "
    "line on stderr and exits with status 2."
)


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m shepherd2d`` and every sub-command."""
    parser = CommandParser(prog="python -m shepherd2d", description=DESCRIPTION, epilog=EPILOG)
    sub = parser.add_subparsers(
        dest="command",
        required=True,
        parser_class=CommandParser,
        title="commands",  # no metavar: it would rename "argument command" in errors
    )
    episode.add_parser(sub)
    bench.add_parser(sub)
    calibrate.add_parser(sub)
    render.add_parser(sub)
    play.add_parser(sub)
    teams.add_parser(sub)
    warmup.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m shepherd2d`` with ``argv``; the exit status."""
    from policies import PolicyError

    parser = build_parser()
    try:
        with stdout_checked():  # a failed print (also of --help) names stdout
            try:
                args = parser.parse_args(argv)
            except SystemExit as exc:  # bad options (already reported in one line) or --help
                return exc.code if isinstance(exc.code, int) else EXIT_USAGE
            return int(args.func(args))
    except (ScenarioError, PolicyError, OutputError, UsageError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:  # atomic writes leave no partial file behind
        sys.stderr.write("interrupted\n")
        forget_unhandled_interrupt()
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. piped into head
        return 0
    except OSError as exc:  # any other failed read or write: one line, never a traceback
        sys.stderr.write(f"error: {describe_os_error(exc)}\n")
        return EXIT_USAGE
