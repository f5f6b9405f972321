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
from collections.abc import Sequence
from pathlib import Path

from shepherd2d.fileio import atomic_path

POLICIES = ("strombom", "cadsheep", "nn")
COLUMNS = ("map", "route", "policy", "noise", "success_rate", "median_steps_success", "episodes")


def collect(folder: Path) -> list[dict[str, str]]:
    """One row per (map, route, policy, noise) found under ``folder``."""
    rows = []
    for summary in sorted(folder.glob("*-route-*/summary.csv")):
        name = summary.parent.name
        map_name, _, route = name.rpartition("-route-")
        with summary.open() as f:
            for r in csv.DictReader(f):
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


def figure(rows: Sequence[dict[str, str]], path: Path) -> None:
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
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def obstacles_csv(rows: Sequence[dict[str, str]]) -> str:
    """``obstacles.csv``'s text: :data:`COLUMNS`, one line per row."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


__all__ = ["COLUMNS", "POLICIES", "collect", "figure", "markdown", "obstacles_csv"]
