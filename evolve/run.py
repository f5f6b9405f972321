"""The evolution loop: Algorithm 1 on a :class:`~evolve.problem.ShepherdProblem`.

:class:`Evolution` asks the searcher for the generation's genomes, has the problem score
them through a backend, records the generation and tells the searcher.  Everything else
a run does -- progress bars, the per-generation lines, checkpoints and output files --
watches the loop as an :class:`Observer` (:mod:`evolve.observers`,
:class:`evolve.checkpoint.RunFiles`), so the loop itself writes and prints nothing and
the same loop serves the command line, the sweep's jobs, benchmarks and tests.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from policies.mlp import NeuralPolicy

from .backends import Backend
from .config import RunConfig
from .ga import GeneticAlgorithm
from .problem import Evaluation, ShepherdProblem, replay_chain


@dataclass
class RunState:
    """Progress of a run: what the checkpoint holds."""

    ga: GeneticAlgorithm
    completed: int = 0
    """Generations finished."""
    history: list[dict[str, float]] = field(default_factory=list)
    """One record per finished generation (the rows of ``history.csv``)."""
    best: dict[str, Any] | None = None
    """The fittest individual of the last finished generation and how it scored."""


class Observer:
    """Watches an :class:`Evolution`; override the events you need (all do nothing here).

    Events of one generation, in order: :meth:`on_generation_start`, :meth:`on_chunk` per
    finished piece of the population, :meth:`on_evaluation_end` (also when the evaluation
    is interrupted), then :meth:`on_generation` once the generation is recorded.
    """

    def on_generation_start(self, generation: int) -> None:
        """``generation`` (counted from 1) is about to be evaluated."""

    def on_chunk(self, evaluations: Sequence[Evaluation]) -> None:
        """Some individuals of the current generation have their fitness."""

    def on_evaluation_end(self) -> None:
        """The generation's evaluation is over, finished or not."""

    def on_generation(self, state: RunState, record: dict[str, float]) -> None:
        """The generation is recorded: ``record`` is its history row, ``state`` the run's."""


class Evolution:
    """Runs Algorithm 1 on a :class:`ShepherdProblem` through a backend.

    ``observers`` are told of every generation, in their order (files before the line
    that reports them); with none the loop runs silently and writes nothing.
    """

    def __init__(
        self,
        config: RunConfig,
        backend: Backend,
        *,
        state: RunState | None = None,
        observers: Sequence[Observer] = (),
    ) -> None:
        self.config = config
        self.backend = backend
        self.state = state or RunState(ga=GeneticAlgorithm(config=config.ga))
        self.observers = list(observers)
        self.problem = ShepherdProblem(scenario=config.scenario, config=config)
        self.last_evaluations: list[Evaluation] = []
        """Per-individual results of the last generation, in population order."""
        self.episodes_run = 0
        """Episodes simulated by this object (training and held-out)."""
        self.env_steps = 0
        """Training env-steps (one episode advanced one step) simulated by this object."""

    def run_generation(self) -> dict[str, float]:
        """Evaluate the current population, record it, and move the searcher on."""
        cfg, st = self.config, self.state
        g = st.ga.generation
        chains = st.ga.ask()
        seeds = self.problem.episode_seeds(cfg.ga.seed, g)
        start = time.perf_counter()
        for observer in self.observers:
            observer.on_generation_start(g)

        def on_chunk(part: list[Evaluation]) -> None:
            for observer in self.observers:
                observer.on_chunk(part)

        try:
            evaluations = self.problem.evaluate(chains, seeds, self.backend, on_chunk)
        finally:
            for observer in self.observers:
                observer.on_evaluation_end()
        self.episodes_run += len(chains) * len(seeds)
        self.env_steps += sum(ep.steps for e in evaluations for ep in e.episodes)
        self.last_evaluations = evaluations
        fitness = [e.fitness for e in evaluations]
        top = int(np.argsort(-np.asarray(fitness), kind="stable")[0])
        best_so_far = max([fitness[top], *(r["best"] for r in st.history)])
        st.ga.tell(fitness)
        st.completed = g
        st.best = {
            "chain": chains[top],
            "fitness": fitness[top],
            "generation": g,
            "success_rate": evaluations[top].success_rate,
            "mean_steps": evaluations[top].mean_steps,
            "episode_seeds": seeds,
        }
        record = {
            "generation": g,
            "best": fitness[top],
            "mean": math.fsum(fitness) / len(fitness),
            "median": float(statistics.median(fitness)),
            "worst": min(fitness),
            "best_so_far": best_so_far,
            "seconds": round(time.perf_counter() - start, 3),
        }
        st.history.append(record)
        for observer in self.observers:
            observer.on_generation(st, record)
        return record

    def train(self) -> RunState:
        """Generations until ``config.generations`` are done; returns the state."""
        while self.state.completed < self.config.generations:
            self.run_generation()
        return self.state

    def best_params(self) -> np.ndarray:
        """Weights of the fittest individual of the last finished generation."""
        assert self.state.best is not None
        return replay_chain(self.state.best["chain"], self.config.ga.sigma)

    def best_policy(self, name: str = "nn") -> NeuralPolicy:
        """The fittest individual of the last finished generation as a dog policy."""
        assert self.state.best is not None
        return self.problem.decode(self.state.best["chain"], name=name)


__all__ = ["Evolution", "Observer", "RunState"]
