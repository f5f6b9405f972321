"""How reliably a selection protocol ranks one generation of networks.

A searcher moves on the ranking of a generation: the GA breeds from its fittest T and
keeps the elite, CMA-ES recombines its best half by rank.  How often that ranking is the
true one depends on how many episodes each individual runs, so a cheaper protocol must
be measured against a dearer one on the *same* networks.

The measurement (``tools/ranking_reliability.py``; docs/MODEL.md, "The definitive
study's protocol"):

1. Take a real first generation: the searcher a study run starts with
   (:func:`evolve.core.run.make_searcher`), asked for its population.
2. Run every network on the same ``reference`` seeds (100 by default); the mean
   fitness (Eq. 14) there stands for each network's true quality.
3. Run them on ``repeats`` further blocks of fresh seeds, as many as the dearest
   protocol needs, and let each protocol rank the population from each block alone:
   plain evaluation is the block's mean; racing (:func:`race_values`) replays exactly
   what :meth:`evolve.core.run.Evolution._race` would have run and ranked.
4. Score each ranking against the reference: Spearman's rho over the whole
   generation, how many of the true top half it selects, and the regret of its top
   individual (the reference fitness given up by taking it rather than the true best).

Every episode's result depends only on its network and its seed (the batched world's
guarantee), so the blocks replay exactly what the protocols would have seen.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shepherd2d.scenario import Scenario

from ..core.problem import ChunkTask, evaluate_chunk, split
from ..core.run import race_survivors, ranking_values
from .stats import spearman


def fitness_matrix(
    scenario: Scenario,
    weights: Sequence[Sequence[float]],
    seeds: Sequence[int],
    backend: Any,
    *,
    distance: str = "final",
    value: str = "fitness",
) -> np.ndarray:
    """``(networks, seeds)`` Eq. 14 fitness (or, ``value="success"``, 1.0 for a success and
    0.0 otherwise) of every network on every seed, the networks cut into the backend's
    chunks (the values do not depend on the cut)."""
    if value not in ("fitness", "success"):
        raise ValueError(f"value: expected fitness or success, got {value!r}")
    rows = [tuple(float(v) for v in w) for w in weights]
    tasks = [
        ChunkTask(
            scenario=scenario,
            sigma=1.0,  # unused: the genomes are the weights themselves
            chains=tuple(part),
            seeds=tuple(int(s) for s in seeds),
            distance=distance,
            encoding="weights",
        )
        for part in split(rows, backend.chunks_for(len(rows)))
    ]
    results = backend.map(evaluate_chunk, tasks)
    return np.array(
        [[float(getattr(ep, value)) for ep in e.episodes] for part in results for e in part],
        dtype=np.float64,
    )


def matrix_problem(
    scenario: Scenario, networks: int, seeds: int, workers: int | None, matrices: int = 1
) -> str | None:
    """Why :func:`fitness_matrix` of ``networks`` x ``seeds`` (``matrices`` times) may not
    run, known before it does: its largest batch (the most networks one chunk of the
    backend holds, on every seed) or its whole work (:mod:`shepherd2d.scenario.budget`)."""
    from shepherd2d.scenario import batch_problem, body_steps, work_problem

    from ..core.backends import CHUNKS_PER_WORKER, MIN_CHUNKS, default_workers

    count = workers if workers is not None else default_workers()
    chunks = max(1, min(networks, max(MIN_CHUNKS, CHUNKS_PER_WORKER * count)))
    batch = -(-networks // chunks) * seeds
    problem = batch_problem(batch, scenario.n_sheep, scenario.n_dogs)
    if problem is not None:
        return problem
    total = matrices * body_steps(networks * seeds, scenario.max_steps, scenario.n_sheep,
                                  scenario.n_dogs)  # fmt: skip
    return work_problem(total)


def race_values(block: np.ndarray, plan: Sequence[tuple[int, int]]) -> np.ndarray:
    """The ranking values racing gives a generation whose episode fitness is ``block``
    (``(networks, E)``, episodes in seed order), through the loop's own
    :func:`~evolve.core.run.race_survivors` and :func:`~evolve.core.run.ranking_values`
    (``plan`` is :meth:`evolve.core.config.EvolveConfig.racing_plan`; one stage of E
    episodes is plain evaluation)."""
    block = np.asarray(block, dtype=np.float64)
    n = block.shape[0]
    if block.ndim != 2 or not plan or block.shape[1] < plan[-1][1]:
        raise ValueError(f"block: needs {plan[-1][1] if plan else '?'} episodes per network")
    fitness = [0.0] * n
    stage = [0] * n
    alive = list(range(n))
    for s, (survivors, count) in enumerate(plan):
        if s > 0:
            alive = race_survivors(alive, fitness.__getitem__, survivors)
        for i in alive:
            fitness[i] = math.fsum(block[i, :count]) / count
            stage[i] = s
    return np.array(ranking_values(fitness, stage))


def top(values: np.ndarray, k: int) -> list[int]:
    """The ``k`` highest-valued indices, ties to the lower index (as the searchers rank)."""
    return [int(i) for i in np.argsort(-np.asarray(values), kind="stable")[:k]]


@dataclass(frozen=True)
class Reliability:
    """How one protocol's rankings of one generation compare with the reference."""

    spearman: tuple[float, ...]
    """Spearman's rho between each block's ranking values and the reference fitness."""
    top_half: tuple[float, ...]
    """Fraction of the reference's top half that each block's top half holds."""
    regret: tuple[float, ...]
    """Reference fitness of the true best minus that of each block's top individual."""

    def summary(self) -> dict[str, float]:
        """Means over the blocks (and rho's standard error)."""
        rho = np.array(self.spearman)
        return {
            "spearman": float(rho.mean()),
            "spearman_se": float(rho.std(ddof=1) / math.sqrt(len(rho))) if len(rho) > 1 else 0.0,
            "top_half": float(np.mean(self.top_half)),
            "regret": float(np.mean(self.regret)),
        }


def reliability(
    reference: np.ndarray, blocks: Sequence[np.ndarray], plan: Sequence[tuple[int, int]]
) -> Reliability:
    """Score ``plan``'s ranking of each block (``(networks, >= E)`` fitness) against the
    ``reference`` fitness (one value per network)."""
    reference = np.asarray(reference, dtype=np.float64)
    half = max(1, len(reference) // 2)
    truth = set(top(reference, half))
    rho, overlap, regret = [], [], []
    for block in blocks:
        values = race_values(block, plan)
        rho.append(float(spearman(values, reference)))
        overlap.append(len(truth & set(top(values, half))) / half)
        regret.append(float(reference.max() - reference[top(values, 1)[0]]))
    return Reliability(tuple(rho), tuple(overlap), tuple(regret))


__all__ = ["Reliability", "fitness_matrix", "race_values", "reliability", "top"]
