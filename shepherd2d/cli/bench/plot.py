"""The scaling figure: cost per step against flock size (``bench --plot``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ...fileio import atomic_path


def plot_scaling(report: dict[str, Any], path: Path) -> None:
    """Cost per step against flock size on log-log axes, beside the line through N = 500
    with slope 1 (cost proportional to N)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = report["scaling"]
    sizes = np.array([int(n) for n in rows])
    ms = np.array([rows[n]["ms_per_step"] for n in rows])
    anchor = ms[list(sizes).index(500)] if 500 in sizes else ms[-1]
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    ax.loglog(sizes, ms, "o-", label="one episode, Strombom")
    ax.loglog(sizes, anchor * sizes / 500.0, "--", color="grey", label="linear in N (through 500)")
    ax.set(xlabel="sheep N (paddock grown with N: Scenario.for_flock)", ylabel="ms per step")
    ax.set_title(report["machine"], fontsize=9)
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
