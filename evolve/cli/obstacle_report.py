"""``evolve-obstacles`` (``python -m evolve.obstacle_report DIR``): the obstacle study in
one table and one figure.

``DIR`` holds one sweep per map and route setting, named ``MAP-route-true`` and
``MAP-route-false`` (the commands are in docs/RESULTS.md).  From their ``summary.csv`` files
this writes ``DIR/obstacles.csv`` (map, route, policy, noise, success, median steps of the
successful episodes, episodes) and ``DIR/fig_obstacles.png`` (success per map, policy and
route setting), and prints the table as Markdown (:mod:`evolve.study.obstacle_report`).
Anything but one folder is the one usage line on stderr and exit status 2; so is a
malformed summary (one line naming the file and line), and then nothing is written:
every summary is read and checked first, and the two files are renamed into place
together.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from shepherd2d.cli.common import EXIT_USAGE, UsageError
from shepherd2d.fileio import write_files_atomic

from ..study.obstacle_report import ReportError, collect, figure_png, markdown, obstacles_csv
from .common import HelpFormatter, claimed_out, command_main

USAGE = "usage: python -m evolve.obstacle_report DIR (a folder of sweeps)\n"
"""What bad arguments print (stderr)."""


class _UsageLineParser(argparse.ArgumentParser):
    """Bad arguments print :data:`USAGE` and exit with status 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(USAGE)
        raise SystemExit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evolve-obstacles`` (``python -m evolve.obstacle_report``)."""
    p = _UsageLineParser(
        prog="evolve-obstacles",
        description="The obstacle study in one table and one figure "
        "(also `python -m evolve.obstacle_report`).",
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "folder",
        metavar="DIR",
        type=Path,
        help="a folder of sweeps named MAP-route-true and MAP-route-false",
    )
    return p


def run_command(args: argparse.Namespace) -> int:
    """Read and check every summary, then write both files together; the exit status."""
    folder: Path = args.folder
    if not folder.is_dir():
        sys.stderr.write(USAGE)
        return EXIT_USAGE
    with claimed_out(folder, "DIR", prog="evolve-obstacles"):  # one report writes here
        rows = collect(folder)  # every summary is checked before anything is written
        if not rows:
            raise UsageError(f"{folder}: no MAP-route-true|false/summary.csv found")
        table = markdown(rows)
        write_files_atomic(
            {
                folder / "obstacles.csv": obstacles_csv(rows),
                folder / "fig_obstacles.png": figure_png(rows),
            }
        )
    print(table)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evolve-obstacles`` with ``argv`` (default: the process's arguments); the exit
    status."""
    return command_main(argv, build_parser(), run_command, flags={}, errors=(ReportError,))
