"""The searcher: Algorithm 1 of the paper on seed-chain genomes.

Genome (Such et al. 2017, "Deep Neuroevolution"; the paper's "indirect encoding ... by
its id"): an individual is the list of seeds that made it.  ``chain[0]`` stands for the
initial individual, every later seed for one mutation.  The searcher only ever handles
chains; what they mean -- weights ``init(chain[0])`` plus ``sigma * N(0, I)`` per later
seed -- is the problem's business (:func:`evolve.core.problem.replay_chain`), so checkpoints
and worker messages carry chains, never weight blobs, and this module knows nothing of
networks.

Algorithm 1, one generation (M individuals, truncation T, elite E, sigma):

1. every individual is evaluated (by the problem, on the generation's episode seeds);
2. the population is sorted by fitness, descending (ties keep population order);
3. the E fittest are copied unchanged into the next generation (and are evaluated
   again there: an elite keeps its genome, not its old score);
4. each of the other M - E places gets a parent drawn uniformly from the top T, plus one
   mutation seed.

Randomness is derived, not carried: the generator for (run seed, generation, stream) is
``Generator(PCG64(SeedSequence([seed, generation, stream])))``, so the state of a run is
just its population and its generation number, and a resumed run draws exactly what an
uninterrupted one would.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .config import GAConfig

Chain = list[int]
"""A genome: the seeds that made an individual, oldest first."""

STREAM_INIT = 0
"""Stream of the initial population's seeds (generation 0)."""
STREAM_EPISODES = 1
"""Stream of a generation's episode seeds (drawn by the problem)."""
STREAM_OFFSPRING = 2
"""Stream of a generation's parent choices and mutation seeds."""
SEED_LIMIT = 2**32
"""Chain seeds are drawn from [0, 2**32)."""


def derived_rng(seed: int, generation: int, stream: int) -> np.random.Generator:
    """The generator of one (run seed, generation, stream): same inputs, same draws."""
    if seed < 0:
        raise ValueError(f"seed: must be >= 0, got {seed}")
    return np.random.Generator(
        np.random.PCG64(np.random.SeedSequence([int(seed), int(generation), int(stream)]))
    )


class GeneticAlgorithm:
    """Ask/tell searcher over seed chains.

    ``population`` is the generation to evaluate now (``generation``, counted from 1);
    :meth:`tell` takes its fitness values and moves to the next generation.
    """

    def __init__(
        self,
        *,
        config: GAConfig,
        population: Sequence[Sequence[int]] | None = None,
        generation: int = 1,
    ) -> None:
        self.config = config
        self.generation = generation
        if population is None:
            rng = derived_rng(config.seed, 0, STREAM_INIT)
            seeds = rng.integers(0, SEED_LIMIT, size=config.population)
            population = [[int(s)] for s in seeds]
        if len(population) != config.population:
            raise ValueError(
                f"population: {len(population)} chains for a population of {config.population}"
            )
        self.population: list[Chain] = [[int(s) for s in c] for c in population]
        self.last_ranking: list[int] = []
        """Indices of the last told population, fittest first."""
        self.last_parents: list[int] = []
        """For each offspring of the last tell, the rank (0 = fittest) of its parent."""

    def ask(self) -> list[Chain]:
        """The chains to evaluate for the current generation (copies)."""
        return [list(c) for c in self.population]

    def tell(self, fitness: Sequence[float]) -> list[Chain]:
        """Select and mutate: returns (and adopts) the next generation's population."""
        cfg = self.config
        values = np.asarray(fitness, dtype=np.float64)
        if values.shape != (cfg.population,):
            raise ValueError(f"fitness: expected {cfg.population} values, got {values.shape}")
        if not np.all(np.isfinite(values)):
            raise ValueError("fitness: values must be finite")
        ranking = [int(i) for i in np.argsort(-values, kind="stable")]
        ranked = [self.population[i] for i in ranking]
        elites = [list(c) for c in ranked[: cfg.elite]]
        rng = derived_rng(cfg.seed, self.generation, STREAM_OFFSPRING)
        offspring, parents = [], []
        for _ in range(cfg.population - cfg.elite):
            rank = int(rng.integers(0, cfg.parents))
            mutation = int(rng.integers(0, SEED_LIMIT))
            offspring.append([*ranked[rank], mutation])
            parents.append(rank)
        self.last_ranking = ranking
        self.last_parents = parents
        self.population = elites + offspring
        self.generation += 1
        return self.ask()

    def state_dict(self) -> dict[str, Any]:
        """JSON-ready state: the next generation's number and population."""
        return {"generation": self.generation, "population": self.ask()}

    @classmethod
    def from_state(cls, config: GAConfig, state: dict[str, Any]) -> GeneticAlgorithm:
        """The searcher :meth:`state_dict` described (a checkpoint's)."""
        return cls(
            config=config, population=state["population"], generation=int(state["generation"])
        )


__all__ = [
    "SEED_LIMIT",
    "STREAM_EPISODES",
    "STREAM_INIT",
    "STREAM_OFFSPRING",
    "Chain",
    "GAConfig",
    "GeneticAlgorithm",
    "derived_rng",
]
