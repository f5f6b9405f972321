"""The end of a run: its final files, the held-out comparison with Strombom and the video.

Held-out seeds are ``10**9, 10**9 + 1, ...`` (:data:`evolve.core.problem.HELDOUT_BASE`):
training episode seeds are drawn below ``10**9``, and every run (any noise level, any
run seed) is compared on the same held-out episodes.

Files added to the run folder: ``convergence.png`` (fitness over generations),
``heldout.json`` (the comparison) and ``best-vs-strombom.mp4`` (the best policy beside
Strombom on the first held-out seed).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from shepherd2d.fileio import OutputError, write_text_atomic
from shepherd2d.metrics import summarise

from ..core.problem import (
    HELDOUT_BASE,
    EpisodesTask,
    heldout_seeds,
    metrics_fitness,
    run_episodes_task,
)
from ..core.problem import split as split_items
from ..core.run import Evolution
from .checkpoint import RUN_FILES, RunFiles
from .plotting import plot_convergence

VIDEO_NAME = "best-vs-strombom.mp4"
END_FILES = ("convergence.png", "heldout.json", VIDEO_NAME)
"""The files of a run's end: a finished run resumed to more generations drops them (they
describe its old end) until its new end writes them again."""
RESULT_FILES = (*RUN_FILES, *END_FILES)
"""Every file a run writes in its folder (``evolve --overwrite`` replaces exactly these)."""
VIDEO_EVERY = 4
"""Video frame every this many steps (a 2000-step episode: 500 frames, 17 s at 30 fps)."""

Echo = Callable[[str], None]


def _stderr_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def best_policy(evo: Evolution, out_dir: Path | None) -> Any:
    """The run's best network, named after the file it is saved in (if any)."""
    return evo.best_policy("nn" if out_dir is None else f"nn:{out_dir / 'best.pt'}")


def heldout_comparison(evo: Evolution, out_dir: Path | None, count: int) -> dict[str, Any]:
    """Best policy and Strombom on ``count`` held-out seeds: success rate, median steps,
    mean fitness (the episodes run through the run's backend)."""
    from policies import StrombomPolicy

    seeds = heldout_seeds(count)
    sc = evo.config.scenario
    policies = {"nn": best_policy(evo, out_dir), "strombom": StrombomPolicy()}
    pieces = split_items(seeds, evo.backend.chunks_for(len(seeds)) // 2 or 1)
    tasks = [EpisodesTask(sc, pol, tuple(p)) for pol in policies.values() for p in pieces]
    results = evo.backend.map(run_episodes_task, tasks)
    out: dict[str, Any] = {"seeds": [seeds[0], seeds[-1]], "episodes": count, "policies": {}}
    for j, name in enumerate(policies):
        metrics = [m for part in results[j * len(pieces) : (j + 1) * len(pieces)] for m in part]
        summary = summarise(metrics)
        summary["mean_fitness"] = math.fsum(
            metrics_fitness(m, sc, evo.config.distance) for m in metrics
        ) / len(metrics)
        out["policies"][name] = summary
    evo.episodes_run += 2 * count
    return out


def heldout_lines(report: dict[str, Any]) -> list[str]:
    """The comparison as the lines a run prints."""
    first, last = report["seeds"]
    lines = [
        f"held-out comparison: {report['episodes']} episodes per policy, seeds "
        f"{first}..{last} (never used in training)"
    ]
    for name, s in report["policies"].items():
        label = "nn (best.pt)" if name == "nn" else name
        med = s["median_steps_success"]
        lines.append(
            f"  {label:<13} success {s['success_rate']:>6.1%}  median steps "
            f"{s['median_steps']:>6.0f}  (successful: "
            f"{'-' if med is None else f'{med:.0f}'})  mean fitness "
            f"{s['mean_fitness']:.4f}"
        )
    return lines


def write_final_files(evo: Evolution, out_dir: Path, files: RunFiles | None = None) -> None:
    """Bring the run's files up to the state (``files``: the run's own writer, which knows
    what is on disk; without one the logs are rewritten whole) and draw convergence.png."""
    if evo.state.best is None:
        return
    if files is None:
        files = RunFiles(out_dir, evo.config)
        files.rewrite(evo.state)
    files.write(evo.state)
    sc, cfg = evo.config.scenario, evo.config
    searcher = "" if cfg.algorithm == "ga" else "CMA-ES, "
    plot_convergence(
        out_dir / "convergence.png",
        evo.state.history,
        f"{sc.name}, actuation noise {sc.actuation_noise}, seed {cfg.ga.seed}: {searcher}"
        f"M={cfg.ga.population}, {cfg.episodes_per_eval} episodes/evaluation",
    )


def finish(
    evo: Evolution,
    out_dir: Path | None,
    *,
    video: bool = True,
    progress: bool = True,
    echo: Echo,
    warn: Echo = _stderr_line,
    files: RunFiles | None = None,
) -> dict[str, Any] | None:
    """Final files (through ``files``, the run's writer, if given), the held-out
    comparison (printed, and saved as heldout.json) and the video; returns the comparison
    (None without held-out episodes)."""
    if out_dir is not None:
        write_final_files(evo, out_dir, files)
    report = None
    if evo.config.heldout > 0:
        report = heldout_comparison(evo, out_dir, evo.config.heldout)
        for line in heldout_lines(report):
            echo(line)
        if out_dir is not None:
            write_text_atomic(
                out_dir / "heldout.json", json.dumps(report, indent=1, allow_nan=False) + "\n"
            )
    if video and out_dir is not None:
        render_video(evo, out_dir, progress=progress, echo=echo, warn=warn)
    return report


def render_video(
    evo: Evolution, out_dir: Path, *, progress: bool, echo: Echo, warn: Echo
) -> Path | None:
    """The best policy beside Strombom on the first held-out seed.  A video that cannot be
    made (no renderer, a drawing error) is a warning, the run's results being saved
    already; one that cannot be written (a full disk, ffmpeg failing to finish the file)
    is an :class:`OutputError`: nothing is left at ``out``, and the run must not look
    complete."""
    try:
        from shepherd2d.render import render_episode
    except ImportError as exc:
        warn(f"warning: video skipped: shepherd2d.render is not available ({exc})")
        return None
    from policies import StrombomPolicy

    out = out_dir / VIDEO_NAME
    try:
        # render_episode writes atomically itself
        render_episode(
            evo.config.scenario,
            best_policy(evo, out_dir),
            HELDOUT_BASE,
            out,
            every=VIDEO_EVERY,
            compare=StrombomPolicy(),
            progress=progress,
        )
    except OutputError:
        raise
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        warn(f"warning: video skipped: {type(exc).__name__}: {first[:200]}")
        return None
    echo(f"video: {out} (held-out seed {HELDOUT_BASE}, best policy | strombom)")
    return out


__all__ = [
    "END_FILES",
    "RESULT_FILES",
    "VIDEO_EVERY",
    "VIDEO_NAME",
    "best_policy",
    "finish",
    "heldout_comparison",
    "heldout_lines",
    "render_video",
    "write_final_files",
]
