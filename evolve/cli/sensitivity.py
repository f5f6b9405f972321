"""``evolve-sensitivity`` (``python -m evolve.sensitivity DIR ...``): the claims' verdicts
of finished sweeps.

Prints, as CSV on stdout, the rows ``claims.csv`` would hold for each sweep folder given
(the rules are :mod:`evolve.study.sensitivity`'s); a folder that is not a finished sweep
is one stderr line and exit status 2.  A whole sensitivity study (the sweeps and its
``claims.csv``) is ``evolve-sweep --sensitivity``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shepherd2d.cli.common import OneLineParser, UsageError

from ..study.sensitivity import SweepReadError, claims_csv, folder_verdicts
from .common import HelpFormatter, command_main


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evolve-sensitivity`` (``python -m evolve.sensitivity``)."""
    p = OneLineParser(
        prog="evolve-sensitivity",
        description="The claims' verdict rows of finished sweeps, as CSV on stdout "
        "(also `python -m evolve.sensitivity`).",
        formatter_class=HelpFormatter,
    )
    p.add_argument("folders", nargs="+", type=Path, help="sweep output folders")
    return p


def run_command(args: argparse.Namespace) -> int:
    """Every folder is read and checked before anything is printed; the exit status."""
    rows: list[dict[str, Any]] = []
    for folder in args.folders:
        try:
            rows += folder_verdicts(folder)
        except SweepReadError as exc:
            raise UsageError(f"{folder}: not a finished sweep ({exc})") from None
    sys.stdout.write(claims_csv(rows))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``evolve-sensitivity`` with ``argv`` (default: the process's arguments); the
    exit status."""
    return command_main(argv, build_parser(), run_command, flags={})
