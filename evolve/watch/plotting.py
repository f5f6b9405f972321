"""The matplotlib set-up every figure of the evolution shares, and a run's convergence.png.

Figures use the Agg backend (no display needed) and are written atomically as PNG
(:func:`save_png`); :mod:`evolve.study.figures` draws the sweep's figures with the same two
helpers.  matplotlib is imported only when a figure is drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shepherd2d.fileio import atomic_path


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig: Any, path: Path) -> None:
    """Lay the figure out, write it atomically as PNG and free it."""
    plt = pyplot()
    try:
        fig.tight_layout()
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, format="png", dpi=100)
    finally:
        plt.close(fig)


def plot_convergence(path: Path, history: Sequence[dict[str, float]], title: str) -> None:
    """A run's fitness over generations: the worst..best band, best, mean, median and the
    best so far."""
    plt = pyplot()
    from matplotlib.ticker import MaxNLocator

    gens = [r["generation"] for r in history]
    fig, ax = plt.subplots(figsize=(7.6, 4.0), dpi=100)
    ax.fill_between(
        gens,
        [r["worst"] for r in history],
        [r["best"] for r in history],
        color="tab:blue",
        alpha=0.15,
        label="worst..best",
    )
    ax.plot(gens, [r["best"] for r in history], "o-", color="tab:blue", label="best")
    ax.plot(gens, [r["mean"] for r in history], "s--", color="tab:orange", label="mean")
    ax.plot(gens, [r["median"] for r in history], ":", color="tab:green", label="median")
    ax.plot(
        gens, [r["best_so_far"] for r in history], "-", color="black", lw=1, label="best so far"
    )
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (Eq. 14)")
    ax.set_title(title, fontsize=10)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    save_png(fig, path)


__all__ = ["plot_convergence", "pyplot", "save_png"]
