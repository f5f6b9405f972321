"""The study table of docs/RESULTS.md, printed from a finished sweep folder.

    python tools/study_table.py results/studies/protocol-v2-2026-12-21

One markdown row per noise level, from the folder's own files only: ``summary.csv``
(pooled success, run-level CI, median steps), ``claims.json`` (``a_success``: the
episode-level and run-level tests against Strombom), ``runs.csv`` (held-out success of
the worst and best run, ``below_best``, ``start_network``), ``sweep.json`` (wall time) and,
when the folder still has them, the job files (seconds spent per kind of job).
Nothing is computed that the sweep did not already write, so the table cannot drift from
the files.  Bad input: one line on stderr naming the file, exit 2.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evolve.cli.common import run_tool
from evolve.study.sensitivity import SweepReadError, read_csv_rows, read_json_object
from evolve.study.sweep import BELOW_BEST, job_files
from shepherd2d.cli.common import OneLineParser

SUMMARY_NUMBERS = (
    "noise",
    "success_rate",
    "success_ci_low_runs",
    "success_ci_high_runs",
    "median_steps",
)
RUNS_NUMBERS = ("noise", "heldout_success", "below_best", "start_network")


def header(kind: str, runs: str) -> str:
    """The table's header, its labels from the sweep itself: the kind of noise its levels
    set (``noise`` for the paper's actuation sweep, ``perception noise`` for a perception
    one) and how many runs a level pools."""
    noise = "perception noise" if kind == "perception" else "noise"
    return (
        f"| {noise} | NN pooled ({runs}) | run-level 95 % CI | Strombom | CAD-SHEEP "
        "| NN vs Strombom: episodes p / runs p | NN median steps (Strombom) "
        f"| held-out success, worst / best run | runs below {BELOW_BEST:g} × best "
        "| runs returning Strombom's rule |"
    )


def sweep_kind(folder: Path) -> str:
    """``actuation`` or ``perception`` as the folder's ``sweep.json`` records it (a sweep
    recorded before the kind existed is an actuation sweep)."""
    meta = read_json_object(folder / "sweep.json")
    config = meta.get("config")
    kind = config.get("sweep", "actuation") if isinstance(config, dict) else "actuation"
    if kind not in ("actuation", "perception"):
        _fail(f"{folder / 'sweep.json'}: sweep {kind!r} is neither actuation nor perception")
    return str(kind)


def runs_label(counts: list[int]) -> str:
    """``10 runs`` (every level's count, read from runs.csv), or ``2-3 runs`` when levels
    differ."""
    low, high = min(counts), max(counts)
    return f"{low} run{'s' if low != 1 else ''}" if low == high else f"{low}–{high} runs"


def _fail(message: str) -> None:
    print(f"study_table: {message}", file=sys.stderr)
    raise SystemExit(2)


def _worst_over_best(success: list[float]) -> str:
    """``min / max`` to two places; "–" when every run failed."""
    return f"{min(success) / max(success):.2f}" if max(success) > 0 else "–"


def _p(value: float) -> str:
    return f"{value:.2g}"


def _pct(value: float, digits: int = 1) -> str:
    return f"{100 * value:.{digits}f}%"


def _sign(test: dict[str, Any], key: str) -> str:
    return "+" if float(test[key]) >= 0 else "−"


def table_rows(folder: Path) -> list[str]:
    """The markdown rows (header first) for the sweep in ``folder``."""
    summary = read_csv_rows(folder / "summary.csv", ("policy", *SUMMARY_NUMBERS), SUMMARY_NUMBERS)
    runs = read_csv_rows(folder / "runs.csv", RUNS_NUMBERS, RUNS_NUMBERS)
    claims = read_json_object(folder / "claims.json")
    by = {(row["policy"], row["noise"]): row for row in summary}
    try:
        levels = claims["a_success"]["levels"]
    except (KeyError, TypeError) as exc:
        _fail(f"{folder / 'claims.json'}: no a_success levels ({exc})")
    counts = []
    for level in levels:
        noise = level.get("noise") if isinstance(level, dict) else None
        count = sum(1 for r in runs if r["noise"] == noise)
        if count == 0:
            _fail(f"{folder / 'runs.csv'}: no run at noise {noise!r}")
        counts.append(count)
    if not counts:
        _fail(f"{folder / 'claims.json'}: no level")
    lines = [header(sweep_kind(folder), runs_label(counts)), "|" + "---|" * 10]
    for level in levels:
        try:
            noise = float(level["noise"])
            nn, strombom = by[("nn", noise)], by[("strombom", noise)]
            cad = by[("cadsheep", noise)]
            mine = [r for r in runs if r["noise"] == noise]
            held = [r["heldout_success"] for r in mine]
            episodes, by_runs = level["nn_vs_strombom"], level["nn_vs_strombom_runs"]
            cells = [
                f"{noise:g}",
                _pct(nn["success_rate"]),
                f"{_pct(nn['success_ci_low_runs'], 0)}–{_pct(nn['success_ci_high_runs'], 0)}",
                _pct(strombom["success_rate"], 0),
                _pct(cad["success_rate"], 0),
                f"{_sign(episodes, 'z')} p = {_p(episodes['p'])} / "
                f"{_sign(by_runs, 'diff')} p = {_p(by_runs['p'])}",
                f"{nn['median_steps']:.0f} ({strombom['median_steps']:.0f})",
                f"{_pct(min(held))} / {_pct(max(held))} ({_worst_over_best(held)})",
                f"{sum(r['below_best'] for r in mine):.0f}",
                f"{sum(r['start_network'] for r in mine):.0f}",
            ]
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            where = level.get("noise") if isinstance(level, dict) else level
            _fail(f"{folder}: no complete row at noise {where!r} ({exc})")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def wall_line(folder: Path) -> str:
    """Wall time of every invocation that ran jobs, from ``sweep.json``."""
    meta = read_json_object(folder / "sweep.json")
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


def read_jobs(folder: Path) -> list[tuple[Path, dict[str, Any]]]:
    """Every finished job file of the sweep with its contents, read once (none when
    ``jobs/`` is absent, as in a committed folder)."""
    return [(path, read_json_object(path)) for path in job_files(folder)]


def cost_line(jobs: list[tuple[Path, dict[str, Any]]]) -> str | None:
    """Seconds the job files report, summed by kind (None without job files): the
    training runs, the baselines' and the networks' held-out."""
    if not jobs:
        return None
    totals = {"training": 0.0, "baselines' held-out": 0.0, "networks' held-out": 0.0}
    for path, data in jobs:
        try:
            seconds = float(data["result"]["seconds"])
            kind, policy = data["spec"]["kind"], data["spec"].get("policy")
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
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


def prefix_lines(jobs: list[tuple[Path, dict[str, Any]]], first: int) -> list[str]:
    """Per level, the criterion "every run >= 0.8 x the best" on the first ``first`` held-out
    episodes of each run's evaluation job: what ``--eval-episodes first`` would have given,
    since the networks do not depend on the held-out size and an episode only on its seed."""
    per_level: dict[float, list[float]] = {}
    for path, data in jobs:
        try:
            if (data["spec"]["kind"], data["spec"].get("policy")) != ("eval", "nn"):
                continue
            episodes = data["result"]["episodes"]
            level = float(data["spec"]["level"])
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            _fail(f"{path}: not a sweep evaluation ({exc})")
        if len(episodes) < first:
            _fail(f"{path}: {len(episodes)} held-out episodes, fewer than --first {first}")
        head = episodes[:first]
        per_level.setdefault(level, []).append(sum(bool(e["success"]) for e in head) / first)
    if not per_level:
        _fail("--first: the folder has no evaluation job files of the networks")
    lines = [f"the first {first} held-out episodes of each run:"]
    for level, success in sorted(per_level.items()):
        best = max(success)
        below = sum(s < BELOW_BEST * best for s in success)
        lines.append(
            f"  noise {level:g}: worst / best {min(success):.2f} / {best:.2f} "
            f"({_worst_over_best(success)}), "
            f"{below} of {len(success)} runs below {BELOW_BEST:g} x best"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    """The table, or one stderr line and exit 2; a reader that leaves (``| head``) ends it
    quietly with status 0."""
    return run_tool("study_table", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    p = OneLineParser(prog="study_table", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "sweep", type=Path, help="a finished sweep folder (results/studies/protocol-v2-2026-12-21)"
    )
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
    try:
        print("\n".join(table_rows(args.sweep)))
        print()
        print(wall_line(args.sweep))
        jobs = read_jobs(args.sweep)
        cost = cost_line(jobs)
        if cost is not None:
            print(cost)
        if args.first is not None:
            print("\n".join(prefix_lines(jobs, args.first)))
    except SweepReadError as exc:
        _fail(str(exc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
