"""The problem: score seed-chain genomes by shepherding episodes (Eq. 14).

Fitness of one episode (Eq. 14 with the sign the text means)::

    F = 2 - D / MaxD - t / MaxE

``MaxD`` is the paddock diagonal (``Scenario.diagonal``), ``MaxE`` the step budget
(``Scenario.max_steps``), ``t`` the steps taken (the step of success, or the budget).  The
printed equation *adds* t/MaxE, but the text says "the lower the number of steps taken
... the higher the reward", so the term is subtracted.  F lies in [0, 2]: 2 would be an
instant success with the flock centred on the goal.

``D`` -- ``distance="final"`` (default) or ``"mean"``.  The paper calls D_t "the average
distance between the GCM and the target location at iteration t".  We read "average" as
the average over the sheep -- the GCM *is* the sheep's average position, and the sentence
before Eq. 14 speaks of "the average distance from the sheep to the goal" -- and "at
iteration t" as the last step of the episode, so the default is the final GCM -> goal
distance (``EpisodeMetrics.final_gcm_goal``); with obstacles in the way, the route length
round them (``EpisodeMetrics.final_route_goal``, the same float in open ground), so a flock
parked on the wrong side of a wall near the goal does not score as nearly there.  It also
keeps the two terms doing different jobs: t/MaxE rewards finishing early and D/MaxD tells
how close a failed episode came.
The episode-averaged distance (``distance="mean"``, ``EpisodeMetrics.mean_gcm_goal``)
charges every episode for the flock's start far from the goal (about half the diagonal
in debie2021) and counts slowness twice; it gives a denser signal for early
generations, which is why it is kept as an option.

Worked example (debie2021: L = 500, MaxD = 500 sqrt(2) = 707.1 m, MaxE = 2000): an
episode that succeeds at step 800 with the GCM 10 m from the goal scores
F = 2 - 10/707.1 - 800/2000 = 2 - 0.0141 - 0.4 = 1.5859; one that runs out of steps with
the GCM still 200 m away scores F = 2 - 0.2828 - 1 = 0.7172.

Genomes are seed chains (:mod:`evolve.core.ga`) or, for CMA-ES (:mod:`evolve.core.cmaes`),
the network's 135 weights themselves as a list of floats (the *encoding*, ``"chain"`` or
``"weights"``, :data:`ENCODINGS`); this module alone knows what they stand for
(:func:`genome_weights`, :func:`decode`).  An individual's fitness is the mean over
its evaluation episodes.  All individuals of
a generation run on the same episode seeds, batched in one ``World`` per chunk of
individuals, and an episode's result depends only on its genome and its seed, never on
the chunk it shares, so fitness values are identical whatever the backend or worker count.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from policies.mlp import N_PARAMS, NeuralPolicy, init_params, threshold_params
from shepherd2d.metrics import EpisodeMetrics
from shepherd2d.runner import run_episodes, run_world
from shepherd2d.scenario import Scenario
from shepherd2d.world import World

from .config import DISTANCES, EvolveConfig
from .ga import SEED_LIMIT, STREAM_EPISODES, STREAM_INIT, derived_rng

ENCODINGS = {"ga": "chain", "cmaes": "weights"}
"""What a genome of each searcher is, and the key under which a run's records (archive,
best individual, checkpoint) keep it: a seed chain, or the flattened weights."""

TRAIN_SEED_LIMIT = 10**9
"""Training episode seeds lie in [0, 10**9); held-out seeds start at 10**9."""
HELDOUT_BASE = TRAIN_SEED_LIMIT
"""First held-out seed (10**9): every run and every policy is compared on
``HELDOUT_BASE, HELDOUT_BASE + 1, ...``, never seen in training."""


VALIDATION_BASE = 2 * TRAIN_SEED_LIMIT
"""First validation seed (2*10**9): disjoint from training (< 10**9) and held-out
(10**9 + i, i < 10**9) seeds; every run validates on the same ones."""


def validation_seeds(count: int) -> list[int]:
    """The first ``count`` validation episode seeds."""
    return [VALIDATION_BASE + i for i in range(count)]


def merged(first: Evaluation, more: Evaluation) -> Evaluation:
    """One individual's evaluation on ``first``'s episodes and then ``more``'s (the mean
    over all of them, summed in episode order)."""
    episodes = first.episodes + more.episodes
    return Evaluation(
        fitness=math.fsum(e.fitness for e in episodes) / len(episodes), episodes=episodes
    )


def heldout_seeds(count: int) -> list[int]:
    """The first ``count`` held-out episode seeds."""
    return [HELDOUT_BASE + i for i in range(count)]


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
    init: Callable[[int], np.ndarray] = init_params,
) -> np.ndarray:
    """Weights of a seed chain: ``init(chain[0])`` then ``+ sigma * N(0, I)`` per later seed.

    ``init`` defaults to the policy network's initialisation
    (:func:`policies.mlp.init_params`); each mutation draws a standard normal vector of
    the same length from ``Generator(PCG64(seed))``, so the weights are rebuilt bit for bit
    on any machine from the chain and sigma alone.
    """
    if len(chain) == 0:
        raise ValueError("chain: empty")
    theta = np.array(init(int(chain[0])), dtype=np.float64)
    for s in chain[1:]:
        noise = np.random.Generator(np.random.PCG64(int(s))).standard_normal(theta.shape)
        theta += sigma * noise
    return theta


def genome_weights(genome: Sequence[Any], sigma: float, encoding: str = "chain") -> np.ndarray:
    """The network weights of a genome: a seed chain replayed (:func:`replay_chain`), or
    the weights themselves (``encoding="weights"``, CMA-ES)."""
    if encoding == "chain":
        return replay_chain(genome, sigma)
    if encoding == "weights":
        theta = np.array(genome, dtype=np.float64)
        if theta.shape != (N_PARAMS,):
            raise ValueError(f"weights: expected {N_PARAMS} values, got shape {theta.shape}")
        return theta
    raise ValueError(f"encoding: expected chain or weights, got {encoding!r}")


def entry_weights(entry: dict[str, Any], sigma: float) -> np.ndarray:
    """The weights of a run's record of an individual (best, archive): under ``chain`` a
    GA's genome, under ``weights`` a CMA-ES one."""
    if "weights" in entry:
        return genome_weights(entry["weights"], sigma, "weights")
    return replay_chain(entry["chain"], sigma)


def initial_weights(seed: int, population: int) -> np.ndarray:
    """CMA-ES's initial mean: the GA's first initial individual of the same run seed and
    population (``init_params`` of the first seed of :data:`STREAM_INIT`), so both
    searchers start from the same network."""
    first = derived_rng(seed, 0, STREAM_INIT).integers(0, SEED_LIMIT, size=population)[0]
    return np.array(init_params(int(first)), dtype=np.float64)


def strombom_weights(scenario: Scenario) -> np.ndarray:
    """Strombom's rule on ``scenario`` as the network (:func:`policies.mlp.threshold_params`
    at f_N over the diagonal): the seeded start (``start="strombom"``) takes exactly
    Strombom's decisions."""
    f_n = scenario.model.f_n(scenario.n_sheep)
    return threshold_params(f_n / scenario.diagonal)


def decode(
    genome: Sequence[Any], sigma: float, *, name: str = "nn", encoding: str = "chain"
) -> NeuralPolicy:
    """The dog policy a genome stands for."""
    return NeuralPolicy(genome_weights(genome, sigma, encoding), name=name)


def episode_fitness(distance: float, steps: int, max_distance: float, max_steps: int) -> float:
    """Eq. 14: ``2 - distance / max_distance - steps / max_steps``."""
    return 2.0 - distance / max_distance - steps / max_steps


def metrics_fitness(metrics: EpisodeMetrics, scenario: Scenario, distance: str = "final") -> float:
    """Eq. 14 for one finished episode of ``scenario``."""
    if distance == "final":
        d = metrics.route_goal
    elif distance == "mean":
        d = metrics.mean_gcm_goal
    else:
        raise ValueError(f"distance: expected one of {DISTANCES}, got {distance!r}")
    return episode_fitness(d, metrics.steps, scenario.diagonal, scenario.max_steps)


@dataclass(frozen=True)
class EpisodeScore:
    """What the searcher keeps of one evaluation episode."""

    seed: int
    fitness: float
    success: bool
    steps: int


@dataclass(frozen=True)
class Evaluation:
    """One individual's score on the generation's episodes."""

    fitness: float
    """Mean of the episode fitness values."""
    episodes: tuple[EpisodeScore, ...]

    @property
    def success_rate(self) -> float:
        return sum(e.success for e in self.episodes) / len(self.episodes)

    @property
    def mean_steps(self) -> float:
        return math.fsum(e.steps for e in self.episodes) / len(self.episodes)


@dataclass(frozen=True)
class ChunkTask:
    """Work for one worker: some individuals, all on the same episode seeds."""

    scenario: Scenario
    sigma: float
    chains: tuple[tuple[Any, ...], ...]
    """The genomes (seed chains, or weight vectors with ``encoding="weights"``)."""
    seeds: tuple[int, ...]
    distance: str
    encoding: str = "chain"
    """What ``chains`` hold (:data:`ENCODINGS`)."""


def evaluate_chunk(task: ChunkTask) -> list[Evaluation]:
    """Run ``len(chains) * len(seeds)`` episodes in one batched world; one Evaluation each.

    Module-level (picklable) so process pools and Ray can run it.
    """
    n_ind, n_ep = len(task.chains), len(task.seeds)
    params = np.stack([genome_weights(c, task.sigma, task.encoding) for c in task.chains])
    world = World(task.scenario, [s for _ in range(n_ind) for s in task.seeds])
    policy = NeuralPolicy(params, np.repeat(np.arange(n_ind), n_ep))
    run_world(world, policy)
    metrics = world.metrics()
    out = []
    for i in range(n_ind):
        scores = tuple(
            EpisodeScore(
                seed=m.seed,
                fitness=metrics_fitness(m, task.scenario, task.distance),
                success=m.success,
                steps=m.steps,
            )
            for m in metrics[i * n_ep : (i + 1) * n_ep]
        )
        out.append(Evaluation(fitness=math.fsum(s.fitness for s in scores) / n_ep, episodes=scores))
    return out


@dataclass(frozen=True)
class EpisodesTask:
    """Run one policy on some seeds (held-out comparisons)."""

    scenario: Scenario
    policy: Any
    seeds: tuple[int, ...]


def run_episodes_task(task: EpisodesTask) -> list[EpisodeMetrics]:
    """:func:`shepherd2d.runner.run_episodes` as a picklable one-argument task."""
    return run_episodes(task.scenario, task.policy, task.seeds)[0]


def split(items: Sequence[Any], chunks: int) -> list[list[Any]]:
    """Contiguous, near-equal pieces (at most ``chunks``, none empty), order kept."""
    n = len(items)
    chunks = max(1, min(chunks, n))
    base, extra = divmod(n, chunks)
    out, start = [], 0
    for c in range(chunks):
        size = base + (1 if c < extra else 0)
        out.append(list(items[start : start + size]))
        start += size
    return out


class ShepherdProblem:
    """What a fitness evaluation is: genomes of a generation in, Eq. 14 means out.

    ``config`` gives the encoding of the genomes (the searcher's, :data:`ENCODINGS`),
    sigma (to decode chains), the episodes per evaluation and D; the work runs through any
    map-like backend (:mod:`evolve.core.backends`).
    """

    def __init__(self, *, scenario: Scenario, config: EvolveConfig) -> None:
        self.scenario = scenario
        self.encoding = ENCODINGS[config.algorithm]
        self.sigma = config.ga.sigma
        self.episodes_per_eval = config.episodes_per_eval
        self.distance = config.distance

    def episode_seeds(self, seed: int, generation: int) -> list[int]:
        """The common episode seeds of ``generation`` of the run seeded ``seed``."""
        return episode_seeds(seed, generation, self.episodes_per_eval)

    def decode(self, chain: Sequence[int], *, name: str = "nn") -> NeuralPolicy:
        """The policy an individual of this problem stands for."""
        return decode(chain, self.sigma, name=name, encoding=self.encoding)

    def tasks(
        self, chains: Sequence[Sequence[Any]], seeds: Sequence[int], chunks: int
    ) -> list[ChunkTask]:
        """The work of evaluating ``chains`` on ``seeds``, cut into ``chunks`` pieces."""
        return [
            ChunkTask(
                scenario=self.scenario,
                sigma=self.sigma,
                chains=tuple(tuple(c) for c in part),
                seeds=tuple(int(s) for s in seeds),
                distance=self.distance,
                encoding=self.encoding,
            )
            for part in split(list(chains), chunks)
        ]

    def evaluate(
        self,
        chains: Sequence[Sequence[Any]],
        seeds: Sequence[int],
        backend: Any,
        on_progress: Callable[[list[Evaluation]], None] | None = None,
    ) -> list[Evaluation]:
        """Evaluations in population order; ``on_progress`` gets each finished chunk."""
        if not seeds:
            raise ValueError("seeds: need at least one episode")
        tasks = self.tasks(chains, seeds, backend.chunks_for(len(chains)))
        results = backend.map(evaluate_chunk, tasks, on_result=on_progress)
        return [e for part in results for e in part]


__all__ = [
    "ENCODINGS",
    "HELDOUT_BASE",
    "TRAIN_SEED_LIMIT",
    "VALIDATION_BASE",
    "ChunkTask",
    "EpisodeScore",
    "EpisodesTask",
    "Evaluation",
    "ShepherdProblem",
    "decode",
    "entry_weights",
    "episode_fitness",
    "episode_seeds",
    "evaluate_chunk",
    "genome_weights",
    "heldout_seeds",
    "initial_weights",
    "merged",
    "metrics_fitness",
    "replay_chain",
    "run_episodes_task",
    "split",
    "strombom_weights",
    "validation_seeds",
]
