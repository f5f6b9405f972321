"""Speed of evolution: episodes evaluated per second and the wall time of a small GA run.

``bench_evolve(quick)`` runs a short GA (no files written) on debie2021 at actuation
noise 0.6 with a local process pool over all cores (in-process on one core), and
reports evaluations (episodes) per second, env-steps per second and the run's wall time.
The command line is :mod:`evolve.cli.bench` (``evolve-bench``, ``python -m evolve.bench``).
"""

from __future__ import annotations

import time
from typing import Any

from shepherd2d.scenario import debie2021

from ..core.backends import default_workers, make_backend
from ..core.config import GAConfig, RunConfig
from ..core.run import Evolution


def bench_evolve(quick: bool = False, workers: int | None = None) -> dict[str, Any]:
    """Run a small GA and time it.

    quick: population 8, 2 generations, 4 episodes, 500 steps; otherwise population 20,
    3 generations, 10 episodes, the full 2000-step budget; every individual runs every
    episode (the paper's protocol: no racing, no validation).
    """
    population, generations, episodes, steps = (8, 2, 4, 500) if quick else (20, 3, 10, 2000)
    scenario = debie2021().replace(actuation_noise=0.6, max_steps=steps)
    config = RunConfig(
        scenario=scenario,
        ga=GAConfig(population=population, seed=0),
        generations=generations,
        episodes_per_eval=episodes,
        # the paper's flat protocol: every individual runs every episode, so the figure
        # measures simulation speed with a fixed amount of work
        racing_stages=1,
        validation_episodes=0,
        heldout=0,
    )
    n = default_workers() if workers is None else workers
    start = time.perf_counter()
    with make_backend(n) as backend:
        evo = Evolution(config, backend)
        started = time.perf_counter()
        evo.train()
        train_seconds = time.perf_counter() - started
    wall = time.perf_counter() - start
    episodes_run = evo.episodes_run
    return {
        "workers": n,
        "population": population,
        "generations": generations,
        "episodes_per_eval": episodes,
        "max_steps": steps,
        "episodes": episodes_run,
        "wall_seconds": wall,
        "train_seconds": train_seconds,
        "evaluations_per_second": episodes_run / wall,
        "env_steps_per_second": evo.env_steps / wall,
        "best_fitness": evo.state.history[-1]["best"],
    }


def format_bench(report: dict[str, Any]) -> str:
    return (
        f"evolve: {report['episodes']} episodes (M={report['population']}, "
        f"G={report['generations']}, {report['episodes_per_eval']} episodes/eval, "
        f"{report['max_steps']} steps) on {report['workers']} worker(s) in "
        f"{report['wall_seconds']:.1f} s: {report['evaluations_per_second']:.1f} "
        f"evaluations/s, {report['env_steps_per_second']:.0f} env-steps/s"
    )
