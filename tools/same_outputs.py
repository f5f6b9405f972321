"""Whether two output folders hold the same results, apart from how the runs went.

    python tools/same_outputs.py results/studies/protocol-v2-2026-12-21 /tmp/rerun

Walks both folders (job files included) and compares every file they share: JSON files
(``*.json`` and an evolve run's ``checkpoint``) as data with the fields that record how a
run went removed at any depth (:data:`TIMING_KEYS`: a job's ``seconds``; a sweep's
``wall_seconds``, ``command``, ``commit``, ``invocations`` and its counts of jobs run,
skipped and retried, which a later ``--resume`` changes), CSV files with those columns
removed (an evolve run's ``history.csv`` times each generation), every other file byte for
byte.  Prints one line per file that differs or is missing on one side, then a count, and
exits 0 when every file is the same, 1 when one is not.  A restructuring or a speed-up
that must change no behaviour is checked with it: the same command before and after, then
this.  Bad input (a folder that is not there or holds no file, a file that cannot be read,
a JSON file that does not parse): one line on stderr naming it, exit 2.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import os
import sys
from pathlib import Path
from typing import Any

TIMING_KEYS = frozenset(
    {
        "seconds",
        "wall_seconds",
        "command",
        "commit",
        "invocations",
        "jobs_run",
        "jobs_skipped",
        "jobs_retried",
    }
)
"""Fields that say how long a run took, how it was called, from which commit and which jobs
it ran, not what it found."""


JSON_NAMES = frozenset({"checkpoint"})
"""Files without the ``.json`` suffix that hold JSON (an evolve run's checkpoint)."""


def _fail(message: str) -> None:
    print(f"same_outputs: {message}", file=sys.stderr)
    raise SystemExit(2)


def without_timing(value: Any) -> Any:
    """``value`` with every :data:`TIMING_KEYS` field removed from its objects, at any depth."""
    if isinstance(value, dict):
        return {k: without_timing(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [without_timing(v) for v in value]
    return value


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        _fail(f"{path}: cannot be read ({exc.strerror or exc})")
    raise AssertionError  # unreachable: _fail exits


def _read_json(path: Path) -> Any:
    try:
        return json.loads(_read_bytes(path).decode())
    except (UnicodeDecodeError, ValueError) as exc:
        _fail(f"{path}: not readable JSON ({exc})")


def csv_without_timing(data: bytes) -> list[list[str]]:
    """The rows of a CSV file with every :data:`TIMING_KEYS` column (by its header) removed."""
    rows = list(csv.reader(io.StringIO(data.decode(errors="replace"))))
    if not rows:
        return rows
    keep = [i for i, name in enumerate(rows[0]) if name not in TIMING_KEYS]
    return [[row[i] for i in keep if i < len(row)] for row in rows]


def same_file(a: Path, b: Path) -> bool:
    """JSON: equal once the timing fields are gone; CSV: equal without the timing columns;
    anything else: equal bytes."""
    if a.suffix == ".json" or a.name in JSON_NAMES:
        return without_timing(_read_json(a)) == without_timing(_read_json(b))
    first, second = _read_bytes(a), _read_bytes(b)
    if a.suffix == ".csv":
        return csv_without_timing(first) == csv_without_timing(second)
    return first == second


def files(folder: Path) -> set[Path]:
    """Every file under ``folder``, relative to it (at least one, or exit 2)."""
    if not folder.is_dir():
        _fail(f"{folder}: not a folder")
    try:
        found = {p.relative_to(folder) for p in folder.rglob("*") if p.is_file()}
    except OSError as exc:
        _fail(f"{folder}: cannot be listed ({exc.strerror or exc})")
    if not found:
        _fail(f"{folder}: holds no file to compare")
    return found


def differences(first: Path, second: Path) -> tuple[list[str], int]:
    """One line per file that differs or lies on one side only, and how many are the same."""
    ours, theirs = files(first), files(second)
    lines = [f"only in {first}: {p}" for p in sorted(ours - theirs)]
    lines += [f"only in {second}: {p}" for p in sorted(theirs - ours)]
    same = 0
    for rel in sorted(ours & theirs):
        if same_file(first / rel, second / rel):
            same += 1
        else:
            lines.append(f"differs: {rel}")
    return lines, same


class _OneLineParser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr (no usage dump) and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        _fail(message)


def main(argv: list[str] | None = None) -> int:
    """The comparison's lines; exit 0 when the folders hold the same, 1 when not, 2 on bad
    input (one line), and 0 when a reader of the lines leaves early (``| head``)."""
    try:
        code = _main(argv)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        # the reader left: nothing more to print, and nothing for the interpreter to flush
        with contextlib.suppress(OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        return 0


def _main(argv: list[str] | None) -> int:
    p = _OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("first", type=Path, help="an output folder")
    p.add_argument("second", type=Path, help="the folder to compare it with")
    args = p.parse_args(argv)
    lines, same = differences(args.first, args.second)
    for line in lines:
        print(line)
    print(f"{same} files the same apart from timing, {len(lines)} not")
    return 0 if not lines else 1


if __name__ == "__main__":
    raise SystemExit(main())
