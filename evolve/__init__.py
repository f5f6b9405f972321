"""Neuro-evolution of the dog's behaviour selector (Debie et al. 2021, Algorithm 1).

The evotorch split: a *problem* (:class:`ShepherdProblem`) turns seed-chain genomes into
fitness values by running batched shepherding episodes through a map-like *backend*
(:mod:`evolve.backends`: in-process, a local process pool, or Ray), and a *searcher*
(:class:`GeneticAlgorithm`) moves the population.  :class:`Evolution` ties them together
with checkpoints and output files; ``python -m evolve`` is its command line.
"""

from __future__ import annotations

from .backends import Backend, BackendError, InProcess, ProcessPool, RayBackend, make_backend
from .ga import GAConfig, GeneticAlgorithm, episode_seeds, replay_chain
from .problem import ShepherdProblem, episode_fitness, metrics_fitness
from .run import Evolution, EvolveError, RunConfig

__all__ = [
    "Backend",
    "BackendError",
    "Evolution",
    "EvolveError",
    "GAConfig",
    "GeneticAlgorithm",
    "InProcess",
    "ProcessPool",
    "RayBackend",
    "RunConfig",
    "ShepherdProblem",
    "episode_fitness",
    "episode_seeds",
    "make_backend",
    "metrics_fitness",
    "replay_chain",
]
