"""The searcher: Algorithm 1 of the paper on seed-chain genomes.

Genome (Such et al. 2017, "Deep Neuroevolution"; the paper's "indirect encoding ... by
its id"): an individual is the list of seeds that made it.  ``chain[0]`` seeds the
initial weights, every later seed one mutation ``theta += sigma * N(0, I)``.
:func:`replay_chain` rebuilds the weights bit for bit on any machine from the chain and
sigma alone, so checkpoints and worker messages carry chains, never weight blobs.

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

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

Chain = list[int]

STREAM_INIT = 0
"""Stream of the initial population's seeds (generation 0)."""
STREAM_EPISODES = 1
"""Stream of a generation's episode seeds."""
STREAM_OFFSPRING = 2
"""Stream of a generation's parent choices and mutation seeds."""
SEED_LIMIT = 2**32
"""Chain seeds are drawn from [0, 2**32)."""
TRAIN_SEED_LIMIT = 10**9
"""Training episode seeds lie in [0, 10**9); held-out seeds start at 10**9."""


def derived_rng(seed: int, generation: int, stream: int) -> np.random.Generator:
    """The generator of one (run seed, generation, stream): same inputs, same draws."""
    if seed < 0:
        raise ValueError(f"seed: must be >= 0, got {seed}")
    return np.random.Generator(
        np.random.PCG64(np.random.SeedSequence([int(seed), int(generation), int(stream)]))
    )


def episode_seeds(seed: int, generation: int, count: int) -> list[int]:
    """The episode seeds every individual of ``generation`` is scored on (common random
    numbers), distinct and below :data:`TRAIN_SEED_LIMIT`."""
    rng = derived_rng(seed, generation, STREAM_EPISODES)
    out: list[int] = []
    while len(out) < count:
        s = int(rng.integers(0, TRAIN_SEED_LIMIT))
        if s not in out:
            out.append(s)
    return out


def replay_chain(
    chain: Sequence[int],
    sigma: float,
    init: Callable[[int], np.ndarray] | None = None,
) -> np.ndarray:
    """Weights of a seed chain: ``init(chain[0])`` then ``+ sigma * N(0, I)`` per later seed.

    ``init`` defaults to the policy network's initialisation
    (:func:`policies.neural.init_params`); each mutation draws a standard normal vector of
    the same length from ``Generator(PCG64(seed))``.
    """
    if len(chain) == 0:
        raise ValueError("chain: empty")
    if init is None:
        from policies.neural import init_params

        init = init_params
    theta = np.array(init(int(chain[0])), dtype=np.float64)
    for s in chain[1:]:
        noise = np.random.Generator(np.random.PCG64(int(s))).standard_normal(theta.shape)
        theta += sigma * noise
    return theta


@dataclass(frozen=True)
class GAConfig:
    """Settings of Algorithm 1."""

    population: int = 20
    """M individuals per generation."""
    truncation: float = 0.5
    """Fraction of the population (after sorting) that may parent offspring."""
    elite: int = 1
    """E fittest individuals carried unchanged into the next generation."""
    sigma: float = math.sqrt(0.1)
    """Mutation standard deviation (the paper's 'variance 0.1' is sigma = sqrt(0.1))."""
    seed: int = 0
    """Run seed: with the generation it fixes every random draw."""

    @property
    def parents(self) -> int:
        """T: how many of the fittest may be parents (floor of truncation * M)."""
        return math.floor(self.truncation * self.population + 1e-9)

    def validate(self) -> None:
        """ValueError naming the option for the first impossible setting."""
        if self.population < 2:
            raise ValueError(f"--population: must be at least 2, got {self.population}")
        if not (0.0 < self.truncation <= 1.0):
            raise ValueError(f"--truncation: must lie in (0, 1], got {self.truncation}")
        if self.parents < 1:
            raise ValueError(
                f"--truncation: {self.truncation} of a population of {self.population} "
                f"leaves no parent"
            )
        if not (0 <= self.elite < self.population):
            raise ValueError(
                f"--elite: must lie in [0, population - 1] = [0, {self.population - 1}], "
                f"got {self.elite}"
            )
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"--sigma: must be a positive number, got {self.sigma}")
        if self.seed < 0:
            raise ValueError(f"--seed: must be >= 0, got {self.seed}")


class GeneticAlgorithm:
    """Ask/tell searcher over seed chains.

    ``population`` is the generation to evaluate now (``generation``, counted from 1);
    :meth:`tell` takes its fitness values and moves to the next generation.
    """

    def __init__(
        self,
        config: GAConfig,
        *,
        population: Sequence[Sequence[int]] | None = None,
        generation: int = 1,
    ) -> None:
        config.validate()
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
        return cls(config, population=state["population"], generation=int(state["generation"]))
