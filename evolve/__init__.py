"""Neuro-evolution of the dog's behaviour selector (Debie et al. 2021, Algorithm 1).

Four rooms, one job each, read top-down (the evotorch split of problem, algorithm and
logging); each room imports only from the rooms above it (``tests/test_layers.py``):

- :mod:`evolve.core` -- the evolution itself: :mod:`~evolve.core.config` (every setting,
  validated, named once), :mod:`~evolve.core.problem` (what a fitness evaluation is:
  genomes decoded into networks and scored by shepherding episodes, Eq. 14),
  :mod:`~evolve.core.ga` (the *searcher*, ask/tell on seed-chain genomes, knowing
  nothing of networks), :mod:`~evolve.core.backends` (where the work runs: in-process, a
  process pool, Ray) and :mod:`~evolve.core.run` (the loop, :class:`Evolution`, and the
  :class:`Observer` hooks through which everything else watches it);
- :mod:`evolve.watch` -- observers of one run: progress bars and generation lines, the
  checkpoint and run files, the final report (held-out comparison, video);
- :mod:`evolve.study` -- what the project measures with many runs: the sweep and its job
  store, tables, statistics, figures, the sensitivity verdicts, the obstacle report, the
  re-measurement of the shipped networks and the evolution benchmark;
- :mod:`evolve.cli` -- the command lines (shared helpers in :mod:`evolve.cli.common`,
  then one module per command).

``python -m evolve``, ``python -m evolve.sweep``, ``python -m evolve.sensitivity``,
``python -m evolve.remeasure``, ``python -m evolve.obstacle_report`` and
``python -m evolve.bench`` are thin entry modules calling :mod:`evolve.cli`.

The names below load their module on first use, so ``import evolve.core.ga`` stays free
of the policies, numba and torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "Backend": "core.backends",
    "BackendError": "core.backends",
    "InProcess": "core.backends",
    "ProcessPool": "core.backends",
    "RayBackend": "core.backends",
    "make_backend": "core.backends",
    "CheckpointError": "watch.checkpoint",
    "ConfigError": "core.config",
    "EvolveConfig": "core.config",
    "GAConfig": "core.config",
    "RunConfig": "core.config",
    "SweepConfig": "core.config",
    "GeneticAlgorithm": "core.ga",
    "ShepherdProblem": "core.problem",
    "decode": "core.problem",
    "episode_fitness": "core.problem",
    "episode_seeds": "core.problem",
    "metrics_fitness": "core.problem",
    "replay_chain": "core.problem",
    "Evolution": "core.run",
    "Observer": "core.run",
    "RunState": "core.run",
}

__all__ = [
    "Backend",
    "BackendError",
    "CheckpointError",
    "ConfigError",
    "Evolution",
    "EvolveConfig",
    "GAConfig",
    "GeneticAlgorithm",
    "InProcess",
    "Observer",
    "ProcessPool",
    "RayBackend",
    "RunConfig",
    "RunState",
    "ShepherdProblem",
    "SweepConfig",
    "decode",
    "episode_fitness",
    "episode_seeds",
    "make_backend",
    "metrics_fitness",
    "replay_chain",
]

if TYPE_CHECKING:
    from .core.backends import (
        Backend,
        BackendError,
        InProcess,
        ProcessPool,
        RayBackend,
        make_backend,
    )
    from .core.config import ConfigError, EvolveConfig, GAConfig, RunConfig, SweepConfig
    from .core.ga import GeneticAlgorithm
    from .core.problem import (
        ShepherdProblem,
        decode,
        episode_fitness,
        episode_seeds,
        metrics_fitness,
        replay_chain,
    )
    from .core.run import Evolution, Observer, RunState
    from .watch.checkpoint import CheckpointError


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'evolve' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
