"""The evolution loop: a searcher on a :class:`~evolve.core.problem.ShepherdProblem`.

The searcher is Algorithm 1 (:class:`~evolve.core.ga.GeneticAlgorithm`, the default) or
CMA-ES (:class:`~evolve.core.cmaes.CMAES`, ``algorithm="cmaes"``): both are ask/tell on
the same problem, under the same racing, validation and held-out protocol, so the loop is
one (:func:`make_searcher`).  :class:`Evolution` asks the searcher for the generation's
genomes, has the problem score
them through a backend, records the generation and tells the searcher.  Everything else
a run does -- progress bars, the per-generation lines, checkpoints and output files --
watches the loop as an :class:`Observer` (:mod:`evolve.watch.observers`,
:class:`evolve.watch.checkpoint.RunFiles`), so the loop itself writes and prints nothing and
the same loop serves the command line, the sweep's jobs, benchmarks and tests.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from policies.mlp import NeuralPolicy, init_scales

from .backends import Backend
from .config import GAConfig, RunConfig
from .ga import GeneticAlgorithm
from .problem import (
    ENCODINGS,
    Evaluation,
    ShepherdProblem,
    entry_weights,
    initial_weights,
    merged,
    strombom_weights,
    validation_seeds,
)

Searcher = Any
"""A :class:`~evolve.core.ga.GeneticAlgorithm` or a :class:`~evolve.core.cmaes.CMAES`:
``generation``, ``ask()``, ``tell(values)``, ``state_dict()``."""


def cma_scales() -> np.ndarray:
    """CMA-ES's per-weight initial scales (``CMA_stds``): the initialisation's
    (:func:`policies.mlp.init_scales`) divided by the default ``--sigma`` (sqrt(0.1)), so
    that at the default step size the first generation spreads round x0 exactly as the
    initial networks spread round zero; ``--sigma`` scales that spread.  With sigma0 =
    sqrt(0.1) times the bare init_scales, CMA-ES found no working network on a budget
    where this setting matched Strombom (docs/evolve.md, "CMA-ES beside the GA")."""
    return init_scales() / GAConfig().sigma


def race_survivors(
    alive: Sequence[int], fitness: Callable[[int], float], survivors: int
) -> list[int]:
    """The ``survivors`` fittest of ``alive`` (ties: the lower index), in index order: who
    runs on to the next racing stage (docs/MODEL.md, "Selection protocol")."""
    ranked = sorted(alive, key=lambda i: (-fitness(i), i))
    return sorted(ranked[:survivors])


def ranking_values(fitness: Sequence[float], stage: Sequence[int]) -> list[float]:
    """The values a generation is ranked by: the racing stage reached, then fitness (in
    [0, 2]), so whoever ran the most episodes ranks above whoever was eliminated earlier."""
    return [10.0 * s + f for f, s in zip(fitness, stage, strict=True)]


def start_weights(config: RunConfig) -> np.ndarray:
    """CMA-ES's initial mean: Strombom's rule as the network (``start="strombom"``) or
    the GA's first initial individual of the run seed."""
    if config.start == "strombom":
        return strombom_weights(config.scenario)
    return initial_weights(config.ga.seed, config.ga.population)


def make_searcher(config: RunConfig, state: dict[str, Any] | None = None) -> Searcher:
    """The searcher of ``config.algorithm``: fresh, or the one a checkpoint's ``state``
    describes (pycma is imported only for CMA-ES).  A seeded start's network is also
    the first solution of generation 1 (pycma's injection), so it is raced and scored
    like any other."""
    if config.algorithm == "cmaes":
        from .cmaes import CMAES

        x0 = start_weights(config)
        inject = (x0,) if config.start != "random" else ()
        if state is None:
            return CMAES(config=config.ga, x0=x0, scales=cma_scales(), inject=inject)
        return CMAES.from_state(config.ga, x0, state, scales=cma_scales(), inject=inject)
    if state is None:
        return GeneticAlgorithm(config=config.ga)
    return GeneticAlgorithm.from_state(config.ga, state)


@dataclass
class RunState:
    """Progress of a run: what the checkpoint holds."""

    ga: Searcher
    """The searcher (GA or CMA-ES; the name is the GA's, kept for its checkpoints)."""
    completed: int = 0
    """Generations finished."""
    history: list[dict[str, float]] = field(default_factory=list)
    """One record per finished generation (the rows of ``history.csv``)."""
    best: dict[str, Any] | None = None
    """The network the run returns and how it scored: the last finished generation's
    fittest, or with validation the best validated candidate so far."""
    archive: list[dict[str, Any]] = field(default_factory=list)
    """Validated candidates of the generations so far: a seeded start's network and, with
    ``validation_scope="generations"``, each generation's top individual (empty without
    validation).  Only what every longer run of the same settings holds too: the run's
    end adds its own candidates to :attr:`final`, never here."""
    final: list[dict[str, Any]] = field(default_factory=list)
    """The run's end: the candidates its last configured generation adds -- that
    generation's validated runners-up and, with ``validation_scope="final"``, its top --
    which a run resumed to more generations drops (:meth:`continue_to`)."""
    reopen: dict[str, Any] | None = None
    """After the last configured generation, what that generation was as an ordinary one,
    before the run's end validated :attr:`final`: its ``best`` and its history ``record``.
    A run resumed to more generations continues from these (:meth:`continue_to`), so that
    it equals the run that never stopped; None before the end."""

    def continue_to(self, generations: int) -> None:
        """Undo the run's end when more generations follow (``generations`` beyond
        :attr:`completed`): the last generation gets back the best and history row it had as
        an ordinary generation, and the end's candidates are dropped.  Nothing changes
        otherwise (a finished run resumed to as many generations stays finished)."""
        if self.reopen is None or generations <= self.completed:
            return
        self.best = self.reopen["best"]
        if self.history:
            self.history[-1] = self.reopen["record"]
        self.final = []
        self.reopen = None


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
        self.state = state or RunState(ga=make_searcher(config))
        self.state.continue_to(config.generations)  # a finished run resumed to more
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
        key = ENCODINGS[cfg.algorithm]  # where the records keep a genome: chain or weights
        g = st.ga.generation
        start = time.perf_counter()  # the searcher's ask and tell count too (CMA-ES's cost)
        chains = st.ga.ask()
        seeds = self.problem.episode_seeds(cfg.ga.seed, g)
        for observer in self.observers:
            observer.on_generation_start(g)

        def on_chunk(part: list[Evaluation]) -> None:
            for observer in self.observers:
                observer.on_chunk(part)

        try:
            evaluations, stage = self._race(chains, seeds, on_chunk)
        finally:
            for observer in self.observers:
                observer.on_evaluation_end()
        episodes = sum(len(e.episodes) for e in evaluations)
        self.episodes_run += episodes
        self.env_steps += sum(ep.steps for e in evaluations for ep in e.episodes)
        self.last_evaluations = evaluations
        fitness = [e.fitness for e in evaluations]
        ranking_value = ranking_values(fitness, stage)
        order = [int(i) for i in np.argsort(-np.asarray(ranking_value), kind="stable")]
        top = order[0]
        # the running maximum (the same float as the maximum over every row, in O(1))
        best_so_far = (
            max(fitness[top], st.history[-1]["best_so_far"]) if st.history else fitness[top]
        )

        def entry(i: int) -> dict[str, Any]:
            return {
                key: chains[i],
                "fitness": fitness[i],
                "generation": g,
                "success_rate": evaluations[i].success_rate,
                "mean_steps": evaluations[i].mean_steps,
                "episode_seeds": seeds[: len(evaluations[i].episodes)],
            }

        top_entry = entry(top)
        record = {
            "generation": g,
            "best": fitness[top],
            "mean": math.fsum(fitness) / len(fitness),
            "median": float(statistics.median(fitness)),
            "worst": min(fitness),
            "best_so_far": best_so_far,
            "episodes": episodes,
            "top_validation": None,
            "top_validation_success": None,
            "seconds": 0.0,
        }
        # The state changes only once the generation is complete (validation included):
        # a run stopped during validation still holds the previous generation, exactly as
        # its files on disk do.  What this generation is as an ordinary one (``record``,
        # ``running``) is kept apart from what the run's end adds (``final``, ``best``,
        # ``ended``): a run resumed to more generations continues from the former.
        archive = st.archive
        final: list[dict[str, Any]] = []
        ended = record
        if cfg.validation_episodes > 0:
            if g == 1 and cfg.start != "random":  # the seeded network: always a candidate
                seed_network = start_weights(cfg).tolist()
                for i in order:
                    if chains[i] == seed_network:
                        seeded = entry(i) | {"start": cfg.start}
                        self._validate(seeded, archive)
                        archive = [*archive, seeded]
                        break
            if cfg.validation_scope == "generations":
                self._validate(top_entry, archive)
                record["top_validation"] = top_entry["validation_fitness"]
                record["top_validation_success"] = top_entry["validation_success_rate"]
                if all(e[key] != top_entry[key] for e in archive):
                    archive = [*archive, top_entry]
            # "final" scope: until the last generation only a seeded network is validated
            # a copy: the run's end may validate the top entry itself below
            running = self._chosen(archive) if archive else dict(top_entry)
            best = running
            if g == cfg.generations:  # the run's end: its last candidates join the choice
                ended = dict(record)
                if cfg.validation_scope == "final":
                    self._validate(top_entry, archive)
                    ended["top_validation"] = top_entry["validation_fitness"]
                    ended["top_validation_success"] = top_entry["validation_success_rate"]
                    if all(e[key] != top_entry[key] for e in archive):
                        final.append(top_entry)
                done = {tuple(e[key]) for e in [*archive, *final]}
                for i in order[1 : min(cfg.validation_candidates, len(order))]:
                    if tuple(chains[i]) in done:
                        continue
                    candidate = entry(i) | {"final_candidate": True}
                    self._validate(candidate, [*archive, *final])
                    final.append(candidate)
                    done.add(tuple(chains[i]))
                best = self._chosen([*archive, *final])
        else:
            running = best = top_entry
        st.ga.tell(ranking_value)
        record["seconds"] = ended["seconds"] = round(time.perf_counter() - start, 3)
        st.archive, st.final, st.best = archive, final, best
        st.reopen = {"best": running, "record": record} if g == cfg.generations else None
        st.history.append(ended)
        st.completed = g
        for observer in self.observers:
            observer.on_generation(st, ended)
        return ended

    def _race(
        self,
        chains: Sequence[Any],
        seeds: Sequence[int],
        on_chunk: Any,
    ) -> tuple[list[Evaluation], list[int]]:
        """Evaluate a generation by racing (docs/MODEL.md, "Selection protocol"): each
        individual's evaluation over the episodes it ran, and the last stage it reached."""
        plan = self.config.racing_plan()
        evaluations: list[Evaluation | None] = [None] * len(chains)
        stage = [0] * len(chains)
        alive = list(range(len(chains)))
        done = 0
        for s, (survivors, count) in enumerate(plan):
            if s > 0:
                alive = race_survivors(alive, lambda i: evaluations[i].fitness, survivors)  # type: ignore[union-attr]
            part = self.problem.evaluate(
                [chains[i] for i in alive], seeds[done:count], self.backend, on_chunk
            )
            for i, e in zip(alive, part, strict=True):
                previous = evaluations[i]
                evaluations[i] = e if previous is None else merged(previous, e)
                stage[i] = s
            done = count
        return [e for e in evaluations if e is not None], stage

    def _validate(self, entry: dict[str, Any], known: Sequence[dict[str, Any]]) -> None:
        """Add the validation figures of ``entry``'s network to it (an elite already
        validated, in ``known``, keeps its figures: the same network on the same episodes)."""
        keys = ("validation_fitness", "validation_success_rate", "validation_mean_steps")
        key = ENCODINGS[self.config.algorithm]
        for other in known:
            if other[key] == entry[key]:
                entry.update({key: other[key] for key in keys})
                return
        seeds = validation_seeds(self.config.validation_episodes)
        (result,) = self.problem.evaluate([entry[key]], seeds, self.backend)
        self.episodes_run += len(seeds)
        entry.update(
            zip(keys, (result.fitness, result.success_rate, result.mean_steps), strict=True)
        )

    def _chosen(self, candidates: Sequence[dict[str, Any]]) -> dict[str, Any]:
        """The validated candidate with the highest validation fitness (the earliest of
        equals), flagged when it never succeeded on validation."""
        best = max(enumerate(candidates), key=lambda p: (p[1]["validation_fitness"], -p[0]))[1]
        chosen = dict(best)
        chosen["validation_episodes"] = self.config.validation_episodes
        chosen["flagged"] = chosen["validation_success_rate"] == 0.0
        return chosen

    def train(self) -> RunState:
        """Generations until ``config.generations`` are done; returns the state."""
        while self.state.completed < self.config.generations:
            self.run_generation()
        return self.state

    def best_params(self) -> np.ndarray:
        """Weights of the fittest individual of the last finished generation."""
        assert self.state.best is not None
        return entry_weights(self.state.best, self.config.ga.sigma)

    def best_policy(self, name: str = "nn") -> NeuralPolicy:
        """The fittest individual of the last finished generation as a dog policy."""
        assert self.state.best is not None
        return self.problem.decode(self.state.best[ENCODINGS[self.config.algorithm]], name=name)


__all__ = [
    "Evolution",
    "Observer",
    "RunState",
    "Searcher",
    "make_searcher",
    "race_survivors",
    "ranking_values",
    "start_weights",
]
