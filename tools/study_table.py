"""The study table of docs/RESULTS.md, printed from a finished sweep folder.

    python tools/study_table.py results/protocol

One markdown row per noise level, from the folder's own files only: ``summary.csv``
(pooled success, run-level CI, median steps), ``claims.json`` (``a_success``: the
episode-level and run-level tests against Strombom), ``runs.csv`` (held-out success of
the worst and best run, ``below_best``, ``start_network``), ``sweep.json`` (wall time) and,
when the folder still has them, the job files (seconds spent per kind of job).
Nothing is computed that the sweep did not already write, so the table cannot drift from
the files.  Bad input: one line on stderr naming the file, exit 2.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evolve.study.sweep import BELOW_BEST

HEADER = (
    "| noise | NN pooled (10 runs) | run-level 95 % CI | Strombom | CAD-SHEEP "
    "| NN vs Strombom: episodes p / runs p | NN median steps (Strombom) "
    "| held-out success, worst / best run | runs below 0.8 × best "
    "| runs returning Strombom's rule |"
)


def _fail(message: str) -> None:
    print(f"study_table: {message}", file=sys.stderr)
    raise SystemExit(2)


def _csv(path: Path) -> list[dict[str, str]]:
    try:
        with path.open(newline="") as fh:
            return list(csv.DictReader(fh))
    except OSError as exc:
        _fail(f"{path}: cannot be read ({exc.strerror})")
    raise AssertionError


def _json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        _fail(f"{path}: cannot be read ({exc.strerror})")
    except ValueError as exc:
        _fail(f"{path}: not JSON ({exc})")
    raise AssertionError


def _p(value: float) -> str:
    return f"{value:.2g}"


def _pct(value: float, digits: int = 1) -> str:
    return f"{100 * value:.{digits}f}%"


def _sign(test: dict[str, Any], key: str) -> str:
    return "+" if float(test[key]) >= 0 else "−"


def table_rows(folder: Path) -> list[str]:
    """The markdown rows (header first) for the sweep in ``folder``."""
    summary = _csv(folder / "summary.csv")
    runs = _csv(folder / "runs.csv")
    claims = _json(folder / "claims.json")
    by: dict[tuple[str, float], dict[str, str]] = {}
    try:
        for row in summary:
            by[(row["policy"], float(row["noise"]))] = row
        levels = claims["a_success"]["levels"]
    except (KeyError, TypeError, ValueError) as exc:
        _fail(f"{folder}: summary.csv or claims.json lacks a field ({exc})")
    lines = [HEADER, "|" + "---|" * 10]
    for level in levels:
        try:
            noise = float(level["noise"])
            nn, strombom = by[("nn", noise)], by[("strombom", noise)]
            cad = by[("cadsheep", noise)]
            mine = [r for r in runs if float(r["noise"]) == noise]
            held = [float(r["heldout_success"]) for r in mine]
            episodes, by_runs = level["nn_vs_strombom"], level["nn_vs_strombom_runs"]
            cells = [
                f"{noise:g}",
                _pct(float(nn["success_rate"])),
                f"{_pct(float(nn['success_ci_low_runs']), 0)}–"
                f"{_pct(float(nn['success_ci_high_runs']), 0)}",
                _pct(float(strombom["success_rate"]), 0),
                _pct(float(cad["success_rate"]), 0),
                f"{_sign(episodes, 'z')} p = {_p(episodes['p'])} / "
                f"{_sign(by_runs, 'diff')} p = {_p(by_runs['p'])}",
                f"{float(nn['median_steps']):.0f} ({float(strombom['median_steps']):.0f})",
                f"{_pct(min(held), 1)} / {_pct(max(held), 1)} ({min(held) / max(held):.2f})"
                if held and max(held) > 0
                else "–",
                str(sum(int(r["below_best"]) for r in mine)),
                str(sum(int(r["start_network"]) for r in mine)),
            ]
        except (KeyError, TypeError, ValueError) as exc:
            _fail(f"{folder}: no complete row at noise {level.get('noise')!r} ({exc})")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def wall_line(folder: Path) -> str:
    """Wall time of every invocation that ran jobs, from ``sweep.json``."""
    meta = _json(folder / "sweep.json")
    try:
        invocations = meta.get("invocations") or [meta]
        parts = [
            f"{float(i['wall_seconds']):.0f} s ({int(i['jobs_run'])} jobs)"
            for i in invocations
            if int(i.get("jobs_run", 1)) > 0
        ]
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        _fail(f"{folder / 'sweep.json'}: no wall time ({exc})")
    return "wall time: " + ", ".join(parts)


def cost_line(folder: Path) -> str | None:
    """Seconds the job files report, summed by kind (None when ``jobs/`` is absent, as in
    a committed folder): the training runs, the baselines' and the networks' held-out."""
    jobs = folder / "jobs"
    if not jobs.is_dir():
        return None
    totals = {"training": 0.0, "baselines' held-out": 0.0, "networks' held-out": 0.0}
    for path in sorted(jobs.glob("*/*.json")):
        try:
            data = json.loads(path.read_text())
            seconds = float(data["result"]["seconds"])
            kind, policy = data["spec"]["kind"], data["spec"].get("policy")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            _fail(f"{path}: not a sweep job ({exc})")
        if kind != "eval":
            totals["training"] += seconds
        elif policy == "nn":
            totals["networks' held-out"] += seconds
        else:
            totals["baselines' held-out"] += seconds
    whole = sum(totals.values()) or 1.0
    parts = [f"{k} {v:.0f} s ({100 * v / whole:.0f} %)" for k, v in totals.items()]
    return "job seconds (all workers): " + ", ".join(parts)


def prefix_lines(folder: Path, first: int) -> list[str]:
    """Per level, the criterion "every run >= 0.8 x the best" on the first ``first`` held-out
    episodes of each run's evaluation job: what ``--eval-episodes first`` would have given,
    since the networks do not depend on the held-out size and an episode only on its seed."""
    per_level: dict[float, list[float]] = {}
    paths = sorted((folder / "jobs" / "eval").glob("nn-*.json"))
    if not paths:
        _fail(f"{folder / 'jobs' / 'eval'}: no evaluation job files of the networks")
    for path in paths:
        try:
            data = json.loads(path.read_text())
            episodes = data["result"]["episodes"]
            level = float(data["spec"]["level"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            _fail(f"{path}: not a sweep evaluation ({exc})")
        if len(episodes) < first:
            _fail(f"{path}: {len(episodes)} held-out episodes, fewer than --first {first}")
        head = episodes[:first]
        per_level.setdefault(level, []).append(sum(bool(e["success"]) for e in head) / first)
    lines = [f"the first {first} held-out episodes of each run:"]
    for level, success in sorted(per_level.items()):
        best = max(success)
        below = sum(s < BELOW_BEST * best for s in success)
        ratio = f"{min(success) / best:.2f}" if best > 0 else "–"
        lines.append(
            f"  noise {level:g}: worst / best {min(success):.2f} / {best:.2f} ({ratio}), "
            f"{below} of {len(success)} runs below {BELOW_BEST:g} x best"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", type=Path, help="a finished sweep folder (results/protocol)")
    p.add_argument(
        "--first",
        type=int,
        default=None,
        metavar="N",
        help="also the criterion on each run's first N held-out episodes (needs jobs/)",
    )
    args = p.parse_args(argv)
    if args.first is not None and args.first < 1:
        _fail(f"--first: a whole number >= 1, got {args.first}")
    print("\n".join(table_rows(args.sweep)))
    print()
    print(wall_line(args.sweep))
    cost = cost_line(args.sweep)
    if cost is not None:
        print(cost)
    if args.first is not None:
        print("\n".join(prefix_lines(args.sweep, args.first)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
