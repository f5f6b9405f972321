"""Neuro-evolution of the dog's behaviour selector (Debie et al. 2021, Algorithm 1).

The evotorch split, one module per job:

- :mod:`evolve.config` -- every setting (GA, run, sweep), validated, named once;
- :mod:`evolve.ga` -- the *searcher* (:class:`GeneticAlgorithm`): ask/tell on seed-chain
  genomes, knowing nothing of networks;
- :mod:`evolve.problem` -- the *problem* (:class:`ShepherdProblem`): decodes genomes into
  networks and scores them by batched shepherding episodes (Eq. 14);
- :mod:`evolve.backends` -- where the problem's work runs (in-process, a process pool, Ray);
- :mod:`evolve.run` -- the evolution loop (:class:`Evolution`) and its observers' hooks;
  :mod:`evolve.observers`, :mod:`evolve.checkpoint` and :mod:`evolve.report` watch and
  finish it; :mod:`evolve.cli` is ``python -m evolve``;
- :mod:`evolve.jobs`, :mod:`evolve.sweep`, :mod:`evolve.summary`, :mod:`evolve.stats`,
  :mod:`evolve.figures` -- the sweep (``python -m evolve.sweep``, :mod:`evolve.sweep_cli`).

The names below load their module on first use, so ``import evolve.ga`` stays free of
the policies, numba and torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "Backend": "backends",
    "BackendError": "backends",
    "InProcess": "backends",
    "ProcessPool": "backends",
    "RayBackend": "backends",
    "make_backend": "backends",
    "CheckpointError": "checkpoint",
    "ConfigError": "config",
    "EvolveConfig": "config",
    "GAConfig": "config",
    "RunConfig": "config",
    "SweepConfig": "config",
    "GeneticAlgorithm": "ga",
    "ShepherdProblem": "problem",
    "decode": "problem",
    "episode_fitness": "problem",
    "episode_seeds": "problem",
    "metrics_fitness": "problem",
    "replay_chain": "problem",
    "Evolution": "run",
    "Observer": "run",
    "RunState": "run",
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
    from .backends import Backend, BackendError, InProcess, ProcessPool, RayBackend, make_backend
    from .checkpoint import CheckpointError
    from .config import ConfigError, EvolveConfig, GAConfig, RunConfig, SweepConfig
    from .ga import GeneticAlgorithm
    from .problem import (
        ShepherdProblem,
        decode,
        episode_fitness,
        episode_seeds,
        metrics_fitness,
        replay_chain,
    )
    from .run import Evolution, Observer, RunState


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'evolve' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
