"""The sweep's figures, named after the paper's (matplotlib through
:mod:`evolve.watch.plotting`, which also draws a run's ``convergence.png``):

- ``fig1_convergence.png`` -- best fitness per generation, mean +- sd over runs, per level.
- ``fig2_steps_vs_strombom.png`` -- mean steps +- sd, networks (pooled) and Strombom.
- ``fig3_success.png`` -- success rate with 95% bootstrap CI: networks, Strombom, CAD-SHEEP.
- ``fig4_behaviour_frequency.png`` -- drive / collect / rest shares of the networks.
- ``fig5_steps_vs_cadsheep.png`` -- mean steps +- sd, networks and CAD-SHEEP.
- ``fig6_runs.png`` -- each run's held-out success per level (a strip plot), with the
  heuristics' success: the spread that pooling hides.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..watch.plotting import pyplot, save_png

if TYPE_CHECKING:
    from ..core.config import SweepConfig

FIGURES = (
    "fig1_convergence.png",
    "fig2_steps_vs_strombom.png",
    "fig3_success.png",
    "fig4_behaviour_frequency.png",
    "fig5_steps_vs_cadsheep.png",
    "fig6_runs.png",
)
STYLE = {
    "nn": ("tab:blue", "o-", "NN (evolved, runs pooled)"),
    "strombom": ("tab:red", "s--", "Strombom"),
    "cadsheep": ("tab:green", "^-.", "CAD-SHEEP (our reading)"),
}


def _series(summary: Sequence[dict[str, Any]], policy: str, key: str) -> tuple[list, list]:
    mine = sorted((r for r in summary if r["policy"] == policy), key=lambda r: r["noise"])
    return [r["noise"] for r in mine], [r[key] for r in mine]


def _xlabel(cfg: SweepConfig | None) -> str:
    kind = "actuation" if cfg is None else cfg.sweep
    name = "" if cfg is None or cfg.scenario.name == "debie2021" else f" ({cfg.scenario.name})"
    return f"{kind} noise level{name}"


def fig_convergence(
    path: Path, conv: Sequence[dict[str, Any]], cfg: SweepConfig | None = None
) -> None:
    plt = pyplot()
    from matplotlib.ticker import MaxNLocator

    levels = sorted({float(r["noise"]) for r in conv})
    cmap = plt.get_cmap("viridis")
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, lv in enumerate(levels):
        runs: dict[int, dict[int, float]] = {}
        for r in conv:
            if float(r["noise"]) == lv:
                runs.setdefault(int(r["run"]), {})[int(r["generation"])] = float(r["best"])
        gens = sorted(next(iter(runs.values())))
        data = np.array([[runs[k][g] for g in gens] for k in sorted(runs)])
        mean, sd = data.mean(axis=0), data.std(axis=0, ddof=1) if len(data) > 1 else 0 * data[0]
        color = cmap(i / max(1, len(levels) - 1))
        ax.plot(gens, mean, "-", color=color, lw=1.6, label=f"{lv:g}")
        ax.fill_between(gens, mean - sd, mean + sd, color=color, alpha=0.05)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel("best fitness of the generation (Eq. 14)")
    n = len({int(r["run"]) for r in conv})
    ax.set_title(f"GA convergence: mean ± sd over {n} runs per level", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(title=_xlabel(cfg).split(" (")[0], fontsize=7, ncol=2, loc="lower right")
    save_png(fig, path)


def _band(ax: Any, policy: str, x: list, mid: Any, low: Any, high: Any) -> None:
    """One policy's line in its style, over a light band from ``low`` to ``high``."""
    color, fmt, label = STYLE[policy]
    ax.plot(x, mid, fmt, color=color, label=label)
    ax.fill_between(x, low, high, color=color, alpha=0.15)


def _finish_lines(fig: Any, ax: Any, path: Path) -> None:
    """Grid, legend and the write of a line figure."""
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_png(fig, path)


def _fig_steps(
    path: Path, summary: Sequence[dict[str, Any]], base: str, cfg: SweepConfig | None
) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for policy in ("nn", base):
        x, m = _series(summary, policy, "mean_steps")
        if not x:
            continue
        _, sd = _series(summary, policy, "sd_steps")
        m, sd = np.array(m), np.array(sd)
        _band(ax, policy, x, m, m - sd, m + sd)
    ax.set_xlabel(_xlabel(cfg))
    ax.set_ylabel("steps per episode (mean ± sd)")
    ax.set_title("failed episodes count the full step budget", fontsize=9)
    _finish_lines(fig, ax, path)


def fig_success(
    path: Path, summary: Sequence[dict[str, Any]], cfg: SweepConfig | None = None
) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for policy in ("nn", "strombom", "cadsheep"):
        x, s = _series(summary, policy, "success_rate")
        if not x:
            continue
        _, lo = _series(summary, policy, "success_ci_low")
        _, hi = _series(summary, policy, "success_ci_high")
        _band(ax, policy, x, 100 * np.array(s), 100 * np.array(lo), 100 * np.array(hi))
    ax.set_xlabel(_xlabel(cfg))
    ax.set_ylabel("success rate (%), 95% bootstrap CI")
    ax.set_ylim(-3, 103)
    _finish_lines(fig, ax, path)


def fig_behaviour(
    path: Path, summary: Sequence[dict[str, Any]], cfg: SweepConfig | None = None
) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    x, _ = _series(summary, "nn", "rest_frequency")
    width = 0.8 * (min(np.diff(x)) if len(x) > 1 else 0.1)
    bottom = np.zeros(len(x))
    for key, color in (("drive", "tab:red"), ("collect", "tab:blue"), ("rest", "tab:purple")):
        _, v = _series(summary, "nn", f"{key}_frequency")
        v = 100 * np.array(v)
        ax.bar(x, v, width=width, bottom=bottom, color=color, label=key)
        bottom += v
    ax.set_xlabel(_xlabel(cfg))
    ax.set_ylabel("share of the NN dog's steps (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("behaviour frequency of the evolved networks (runs pooled)", fontsize=10)
    save_png(fig, path)


def fig_runs(path: Path, rows: Sequence[dict[str, Any]], cfg: SweepConfig | None = None) -> None:
    """One dot per evolved network: its success over the held-out episodes, per level
    (spread sideways by run so equal values stay visible); lines: the heuristics."""
    plt = pyplot()
    per_run: dict[tuple[float, Any], list[float]] = {}
    base: dict[tuple[str, float], list[float]] = {}
    for r in rows:
        level = float(r["noise"])
        if r["policy"] == "nn":
            per_run.setdefault((level, r["run"]), []).append(float(r["success"]))
        else:
            base.setdefault((r["policy"], level), []).append(float(r["success"]))
    levels = sorted({lv for lv, _ in per_run})
    step = min(np.diff(levels)) if len(levels) > 1 else 0.1
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for lv in levels:
        runs = sorted((k for k in per_run if k[0] == lv), key=lambda k: str(k[1]))
        xs = lv + step * 0.3 * (np.linspace(-1, 1, len(runs)) if len(runs) > 1 else np.zeros(1))
        ys = [100 * float(np.mean(per_run[k])) for k in runs]
        ax.scatter(xs, ys, s=14, color="tab:blue", alpha=0.75, zorder=3)
    ax.scatter([], [], s=14, color="tab:blue", label="NN, one dot per run")
    for policy in ("strombom", "cadsheep"):
        pts = sorted((lv, float(np.mean(v))) for (p, lv), v in base.items() if p == policy)
        if pts:
            color, style, label = STYLE[policy]
            ax.plot(
                *zip(*[(x, 100 * y) for x, y in pts], strict=True),
                style,
                color=color,
                label=label,
                alpha=0.8,
            )
    ax.set_xlabel(_xlabel(cfg))
    ax.set_ylabel("held-out success (%)")
    ax.set_ylim(-3, 103)
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title("every evolved network, held-out episodes", fontsize=10)
    save_png(fig, path)


def all_figures(
    out: Path,
    rows: Sequence[dict[str, Any]],
    summary: Sequence[dict[str, Any]],
    conv: Sequence[dict[str, Any]],
    cfg: SweepConfig | None = None,
) -> list[Path]:
    paths = [out / name for name in FIGURES]
    fig_convergence(paths[0], conv, cfg)
    _fig_steps(paths[1], summary, "strombom", cfg)
    fig_success(paths[2], summary, cfg)
    fig_behaviour(paths[3], summary, cfg)
    _fig_steps(paths[4], summary, "cadsheep", cfg)
    fig_runs(paths[5], rows, cfg)
    return paths
