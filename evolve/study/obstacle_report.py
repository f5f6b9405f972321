"""The obstacle study in one table and one figure.

A study folder ``DIR`` holds one sweep per map and route setting, named ``MAP-route-true``
and ``MAP-route-false`` (the commands are in docs/RESULTS.md).  From their ``summary.csv``
files :func:`collect` reads one row per map, route, policy and noise level;
:func:`obstacles_csv` is ``DIR/obstacles.csv`` (map, route, policy, noise, success, median
steps of the successful episodes, episodes), :func:`figure` draws ``DIR/fig_obstacles.png``
(success per map, policy and route setting) and :func:`markdown` the table.  The command
line is :mod:`evolve.cli.obstacle_report` (``evolve-obstacles``, ``python -m
evolve.obstacle_report DIR``).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path

from shepherd2d.fileio import write_bytes_atomic

POLICIES = ("strombom", "cadsheep", "nn")
COLUMNS = ("map", "route", "policy", "noise", "success_rate", "median_steps_success", "episodes")


class ReportError(ValueError):
    """A study folder's summaries cannot be read; the message is one line naming the file."""


SUMMARY_COLUMNS = ("policy", "noise", "success_rate", "median_steps_success", "episodes")
"""The columns of a sweep's ``summary.csv`` the report reads."""
ROUTES = ("true", "false")


def _number(path: Path, line: int, column: str, text: str, *, empty: bool = False) -> None:
    """Refuse a cell that is not a finite number (or empty, where ``empty`` allows it)."""
    if empty and text == "":
        return
    try:
        value = float(text)
    except ValueError:
        raise ReportError(f"{path}: line {line}: {column} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ReportError(f"{path}: line {line}: {column} {text!r} is not finite")
    if column == "success_rate" and not 0 <= value <= 1:
        raise ReportError(f"{path}: line {line}: success_rate {text!r} is not in [0, 1]")


def read_summary(path: Path) -> list[dict[str, str]]:
    """The rows of one sweep's ``summary.csv``, every cell the report uses checked:
    :class:`ReportError` naming the file (and line) for a folder, binary data, an empty or
    truncated file, a missing column or a cell that is not a number."""
    try:
        text = path.read_text(encoding="utf-8")
    except IsADirectoryError:
        raise ReportError(f"{path}: a folder, not a file") from None
    except UnicodeDecodeError:
        raise ReportError(f"{path}: not text (binary data)") from None
    except OSError as exc:
        raise ReportError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if not reader.fieldnames:
            raise ReportError(f"{path}: empty (no header line)")
        missing = [c for c in SUMMARY_COLUMNS if c not in reader.fieldnames]
        if missing:
            raise ReportError(f"{path}: no column {missing[0]!r}")
        rows = []
        for r in reader:
            line = reader.line_num
            if any(r.get(c) is None for c in SUMMARY_COLUMNS):
                raise ReportError(f"{path}: line {line}: truncated")
            if not r["policy"]:
                raise ReportError(f"{path}: line {line}: no policy")
            _number(path, line, "noise", r["noise"])
            _number(path, line, "success_rate", r["success_rate"])
            _number(path, line, "median_steps_success", r["median_steps_success"], empty=True)
            _number(path, line, "episodes", r["episodes"])
            rows.append(r)
    except csv.Error as exc:
        raise ReportError(f"{path}: not CSV ({exc})") from None
    if not rows:
        raise ReportError(f"{path}: no rows")
    return rows


def collect(folder: Path) -> list[dict[str, str]]:
    """One row per (map, route, policy, noise) found under ``folder``: every folder named
    ``MAP-route-true|false`` must hold a ``summary.csv``, and every summary is read and
    checked (:func:`read_summary`) before anything is returned."""
    rows = []
    for sweep in sorted(p for p in folder.glob("*-route-*") if p.is_dir()):
        map_name, _, route = sweep.name.rpartition("-route-")
        if route not in ROUTES or not map_name:
            raise ReportError(f"{sweep}: expected a folder named MAP-route-true or MAP-route-false")
        summary = sweep / "summary.csv"
        if not (summary.exists() or summary.is_symlink()):
            raise ReportError(f"{summary}: missing (the sweep did not finish?)")
        for r in read_summary(summary):
            rows.append(
                {
                    "map": map_name,
                    "route": route,
                    "policy": r["policy"],
                    "noise": r["noise"],
                    "success_rate": r["success_rate"],
                    "median_steps_success": r["median_steps_success"],
                    "episodes": r["episodes"],
                }
            )
    return rows


def markdown(rows: Sequence[dict[str, str]]) -> str:
    """Maps down, (policy, noise) across; each cell 'route on / route off' success."""
    maps = list(dict.fromkeys(r["map"] for r in rows))
    noises = sorted({r["noise"] for r in rows}, key=float)
    cell = {(r["map"], r["policy"], r["noise"], r["route"]): r for r in rows}
    head = [f"{p} {n}" for p in POLICIES for n in noises]
    lines = ["| map | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
    for m in maps:
        out = []
        for p in POLICIES:
            for n in noises:
                on, off = cell.get((m, p, n, "true")), cell.get((m, p, n, "false"))

                def pct(r: dict[str, str] | None) -> str:
                    return "–" if r is None else f"{100 * float(r['success_rate']):.0f} %"

                out.append(f"{pct(on)} / {pct(off)}")
        lines.append(f"| {m} | " + " | ".join(out) + " |")
    return "\n".join(lines)


def figure_png(rows: Sequence[dict[str, str]]) -> bytes:
    """The bytes of ``fig_obstacles.png``: success per map, policy and route setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maps = list(dict.fromkeys(r["map"] for r in rows))
    noises = sorted({r["noise"] for r in rows}, key=float)
    cell = {(r["map"], r["policy"], r["noise"], r["route"]): r for r in rows}
    fig, axes = plt.subplots(1, len(noises), figsize=(5.2 * len(noises), 3.6), sharey=True)
    axes = [axes] if len(noises) == 1 else list(axes)
    width = 0.13
    for ax, noise in zip(axes, noises, strict=True):
        for i, policy in enumerate(POLICIES):
            for j, route in enumerate(("true", "false")):
                offset = (2 * i + j - 2.5) * width
                values = [
                    100 * float(cell[(m, policy, noise, route)]["success_rate"])
                    if (m, policy, noise, route) in cell
                    else 0.0
                    for m in maps
                ]
                ax.bar(
                    [k + offset for k in range(len(maps))],
                    values,
                    width,
                    label=f"{policy}, route {'on' if route == 'true' else 'off'}",
                    color=f"C{i}",
                    alpha=1.0 if route == "true" else 0.35,
                )
        ax.set_xticks(range(len(maps)), maps, rotation=30, ha="right")
        ax.set_title(f"actuation noise {noise}")
        ax.set_ylim(0, 105)
    axes[0].set_ylabel("held-out success (%)")
    axes[-1].legend(fontsize=7, ncol=2, loc="lower right")
    fig.tight_layout()
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format="png", dpi=110)
    finally:
        plt.close(fig)
    return buffer.getvalue()


def figure(rows: Sequence[dict[str, str]], path: Path) -> None:
    """Draw ``fig_obstacles.png`` (:func:`figure_png`) into ``path``, atomically."""
    write_bytes_atomic(path, figure_png(rows))


def obstacles_csv(rows: Sequence[dict[str, str]]) -> str:
    """``obstacles.csv``'s text: :data:`COLUMNS`, one line per row."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


__all__ = [
    "COLUMNS",
    "POLICIES",
    "ReportError",
    "collect",
    "figure",
    "figure_png",
    "markdown",
    "obstacles_csv",
    "read_summary",
]
