"""Every setting of an evolution run and of a sweep, in one place.

The frozen dataclasses below are the single source of the settings' names, defaults and
meanings: the command lines build their options from these fields (flag = field name
with dashes, help = the field's docstring, default = the field's default), so nothing is
written twice.  A config checks itself when it is made; an impossible value raises
:class:`ConfigError` naming the *field* (``population: must be at least 2, got 1``),
never a command-line flag -- the command lines translate field names into flags.

- :class:`GAConfig` -- Algorithm 1 itself (the searcher in :mod:`evolve.core.ga`); its
  population, sigma and seed also set CMA-ES (:mod:`evolve.core.cmaes`).
- :class:`EvolveConfig` -- one evolution: which searcher, how long, how fitness is
  measured.
- :class:`RunConfig` -- ``python -m evolve``: an evolution on a scenario plus the
  held-out comparison.
- :class:`SweepConfig` -- ``python -m evolve.sweep``: evolutions over noise levels.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import math
import numbers
import sys
from dataclasses import dataclass, field
from functools import cache
from typing import Any

from shepherd2d.params import Range
from shepherd2d.scenario import (
    EPISODES,
    MAX_EPISODES,
    Scenario,
    batch_problem,
    body_steps,
    work_problem,
)

ALGORITHMS = ("ga", "cmaes")
"""The searchers: Algorithm 1 (:mod:`evolve.core.ga`, the paper's, the default) or CMA-ES
(:mod:`evolve.core.cmaes`, pycma)."""
GA_ONLY_FIELDS = ("truncation", "elite")
"""The :class:`GAConfig` fields CMA-ES has no use for: a CMA-ES run refuses any value
but their defaults."""
DISTANCES = ("final", "mean")
"""What D of Eq. 14 may be: the final GCM-goal distance or its episode mean."""
SWEEPS = ("actuation", "perception")
"""Which noise a sweep's levels set."""
BASELINES = ("strombom", "cadsheep")
"""The hand-written policies a sweep compares the networks with."""
PROTOCOL_FIELDS = ("racing_stages", "validation_episodes", "validation_candidates")
"""The :class:`EvolveConfig` fields of the selection protocol."""
STARTS = ("random", "strombom")
"""Where a search starts: random networks (the paper's) or Strombom's rule written as the
network (:func:`evolve.core.problem.strombom_weights`; CMA-ES only)."""
VALIDATION_SCOPES = ("generations", "final")
"""Which candidates validation scores: each generation's top and the final generation's
top ones, or only the final generation's (and a seeded start's own network)."""
OPTIONAL_FIELDS = {"start": "random", "validation_scope": "generations"}
"""Settings added after runs and sweeps were first stored, with their defaults: a record
names one only where it differs from its default, so older records, folders and
policy files stay byte for byte what they were (:meth:`EvolveConfig.variant`)."""


class FieldError(ValueError):
    """A value that cannot be used, blamed on one named setting (``field``).

    The message is ``"<field>: <detail>"``, one line; front ends that call the setting
    something else (a command-line flag) rebuild it from :attr:`field` and :attr:`detail`.
    """

    def __init__(self, field: str, detail: str) -> None:
        super().__init__(f"{field}: {detail}")
        self.field = field
        self.detail = detail


class ConfigError(FieldError):
    """An impossible setting in a config."""


class BudgetError(ConfigError):
    """Settings whose product is too large (a batch's memory, a run's work), blamed on
    every setting in the product: ``field`` is their names joined by `` x ``, ``factors``
    the names one by one (a command line names each by its flag)."""

    def __init__(self, factors: tuple[str, ...], detail: str) -> None:
        super().__init__(" x ".join(factors), detail)
        self.factors = factors


def _require(ok: bool, name: str, detail: str) -> None:
    if not ok:
        raise ConfigError(name, detail)


def bounded(default: Any, bounds: Range, **metadata: Any) -> Any:
    """A dataclass field with ``default`` whose values must lie in ``bounds``: the one
    statement of the setting's range, which :func:`check_ranges` applies when a config is
    made and the command lines read (``metadata["range"]``) to parse and document it."""
    return field(default=default, metadata={"range": bounds, **metadata})


def check_ranges(config: Any, cls: type) -> None:
    """:class:`ConfigError` for the first field of ``cls`` (declared on ``cls`` itself)
    outside its ``range`` -- or not a number of the default's type at all."""
    own = inspect.get_annotations(cls)
    for f in dataclasses.fields(cls):
        bounds = f.metadata.get("range")
        if bounds is None or f.name not in own:
            continue
        value = getattr(config, f.name)
        whole = isinstance(f.default, int)
        kind = numbers.Integral if whole else numbers.Real
        if isinstance(value, bool) or not isinstance(value, kind):
            kind = "a whole number" if whole else "a number"
            raise ConfigError(f.name, f"must be {kind} in {bounds.text}, got {value!r}")
        problem = bounds.refusal(value)
        if problem is not None:
            raise ConfigError(f.name, problem)


def cma_sigma_floor(popsize: int) -> float:
    """The smallest step size pycma can update with at ``popsize``: its isotropic mean
    shift multiplies by ``sqrt(mueff) / sigma``, which overflows to infinity below
    ``sqrt(mueff) / DBL_MAX`` (and infinity times a zero shift is NaN: the ES is lost after
    one generation).  ``mueff`` of pycma's default weights, ``ln((M + 1) / 2) - ln(i)`` for
    the better half: 1.36e-308 at M = 20, 3.9e-307 at M = 10,000."""
    weights = [math.log((popsize + 1) / 2) - math.log(i) for i in range(1, popsize + 1)]
    positive = [w for w in weights if w > 0]
    mueff = sum(positive) ** 2 / sum(w * w for w in positive)
    return math.sqrt(mueff) / sys.float_info.max


MIN_CMA_SIGMA = 1e-300
"""Smallest ``sigma`` (the initial step size) of a CMA-ES run: above
:func:`cma_sigma_floor` for every population (at most 3.9e-307) by a factor of 2.5e6, room
for the step size to shrink during a run; a run whose step size still falls to the floor
stops in one line (:meth:`evolve.core.cmaes.CMAES.tell`)."""

MAX_POPULATION = 10_000
"""Most individuals per generation (the paper: 20); with the episodes per evaluation it
also sizes a batch, which :func:`_check_budget` bounds."""
MAX_GENERATIONS = 100_000
"""Most generations (the paper: 20)."""
MAX_EPISODES_PER_EVAL = 10_000
"""Most episodes per fitness evaluation (the paper: 10)."""
MAX_RUNS = 1000
"""Most GA runs per level: :func:`run_seed` keeps the seeds of runs below 1000 distinct."""
LEVEL_GRID = 0.01
"""Levels closer than this share their runs' seeds (:func:`run_seed` rounds to 0.01)."""
MAX_LEVELS = 101
"""Most noise levels of a sweep: every level of the 0.01 grid over [0, 1]."""


@dataclass(frozen=True, kw_only=True)
class GAConfig:
    """Settings of Algorithm 1: the searcher's whole world."""

    population: int = bounded(20, Range(2, MAX_POPULATION))
    """M individuals per generation."""
    truncation: float = bounded(0.5, Range(0.0, 1.0, low_open=True))
    """Fraction of the fittest (after sorting) that may parent offspring."""
    elite: int = bounded(1, Range(0, MAX_POPULATION - 1))
    """E fittest individuals carried unchanged into the next generation."""
    sigma: float = bounded(math.sqrt(0.1), Range(0.0, 10.0, low_open=True))
    """Mutation standard deviation (the paper's 'variance 0.1' is sigma = sqrt(0.1)), at
    most 10: thirty times the paper's, beyond any useful step for weights of order one;
    with --algorithm cmaes (where it is the initial step size) at least 1e-300, below which
    pycma's update overflows."""
    seed: int = bounded(0, Range(0, 2**63 - 1))
    """Run seed: with the generation it fixes every random draw (a sweep derives each of
    its runs' seeds from it)."""

    def __post_init__(self) -> None:
        self.validate()

    @property
    def parents(self) -> int:
        """T: how many of the fittest may be parents (floor of truncation * M)."""
        return math.floor(self.truncation * self.population + 1e-9)

    def validate(self) -> None:
        """:class:`ConfigError` naming the field of the first impossible setting."""
        check_ranges(self, GAConfig)
        _require(
            self.parents >= 1,
            "truncation",
            f"{self.truncation} of a population of {self.population} leaves no parent",
        )
        _require(
            0 <= self.elite < self.population,
            "elite",
            f"must lie in [0, population - 1] = [0, {self.population - 1}], got {self.elite}",
        )


@dataclass(frozen=True, kw_only=True)
class EvolveConfig:
    """One evolution, whatever the scenario: the GA, its length and its fitness measure."""

    ga: GAConfig = field(default_factory=GAConfig)
    """The searcher's settings."""
    algorithm: str = field(default="ga", metadata={"choices": ALGORITHMS})
    """The searcher: ga (Algorithm 1, the paper's) or cmaes (CMA-ES, pycma: population =
    its popsize, sigma = its initial step size, same fitness, budget and selection)."""
    generations: int = bounded(20, Range(1, MAX_GENERATIONS))
    """G generations."""
    episodes_per_eval: int = bounded(10, Range(1, MAX_EPISODES_PER_EVAL))
    """Episodes per fitness evaluation, the same seeds for every individual of a
    generation."""
    distance: str = field(default="final", metadata={"choices": DISTANCES})
    """D in Eq. 14: the final GCM-goal distance, or its mean over the episode."""
    racing_stages: int = bounded(3, Range(1, 10))
    """Racing within a generation (docs/MODEL.md, "Selection protocol"): stage s runs its
    survivors up to ceil(E / 2^(S-1-s)) of the E episodes, the better half goes on; 1: every
    individual runs all E (the paper's protocol)."""
    validation_episodes: int = bounded(50, Range(0, MAX_EPISODES))
    """Validation episodes (seeds from 2*10^9) on which the run's returned network is chosen
    among each generation's top individual and the final generation's top candidates; 0:
    the last generation's fittest, as in the paper."""
    validation_candidates: int = bounded(3, Range(1, 1000))
    """How many of the final generation's top-ranked individuals are validated at the end
    (at most the population)."""
    start: str = field(default="random", metadata={"choices": STARTS})
    """Where the search starts: random (the paper's) or strombom (CMA-ES only: the initial
    mean is Strombom's rule written as the network, evaluated in generation 1 and always a
    validation candidate, so a run returns a network at least as good as the heuristic
    on the validation episodes)."""
    validation_scope: str = field(default="generations", metadata={"choices": VALIDATION_SCOPES})
    """What validation scores: generations (each generation's top individual and the final
    generation's top candidates) or final (only the final generation's, and a seeded
    start's network), which costs G - 1 fewer validations."""

    def __post_init__(self) -> None:
        self.validate()

    def variant(self) -> dict[str, str]:
        """The :data:`OPTIONAL_FIELDS` not at their defaults, by name: what identities, job
        specs, sweep records and policy files add (nothing for a run as before they
        existed)."""
        return {
            name: getattr(self, name)
            for name, default in OPTIONAL_FIELDS.items()
            if getattr(self, name) != default
        }

    def validated_count(self) -> int:
        """Most candidates one evolution validates (0 without validation)."""
        if self.validation_episodes == 0:
            return 0
        tops = self.generations if self.validation_scope == "generations" else 1
        return tops + self.validation_candidates + (self.start != "random")

    def protocol(self) -> dict[str, int]:
        """The selection protocol's settings by field name (docs/MODEL.md, "Selection
        protocol"): what checkpoints, sweeps and policy files record of it."""
        return {name: getattr(self, name) for name in PROTOCOL_FIELDS}

    def racing_plan(self) -> tuple[tuple[int, int], ...]:
        """(survivors, cumulative episodes) per racing stage: all M, then the better half
        (at least elite + 1) of the previous stage's survivors."""
        plan, alive = [], self.ga.population
        for s, count in enumerate(self.racing_counts()):
            if s > 0:
                alive = min(alive, max(math.ceil(alive / 2), self.ga.elite + 1))
            plan.append((alive, count))
        return tuple(plan)

    def racing_counts(self) -> tuple[int, ...]:
        """Cumulative episodes per racing stage, strictly increasing, the last being E
        (stages that would repeat a count are merged)."""
        e, stages = self.episodes_per_eval, self.racing_stages
        counts: list[int] = []
        for s in range(stages):
            c = math.ceil(e / 2 ** (stages - 1 - s))
            if not counts or c > counts[-1]:
                counts.append(c)
        return tuple(counts)

    def validate(self) -> None:
        """:class:`ConfigError` naming the field of the first impossible setting."""
        self.ga.validate()
        check_ranges(self, EvolveConfig)
        _require(
            self.distance in DISTANCES,
            "distance",
            f"expected one of {', '.join(DISTANCES)}, got {self.distance!r}",
        )
        _require(
            self.algorithm in ALGORITHMS,
            "algorithm",
            f"expected one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}",
        )
        for name, choices in (("start", STARTS), ("validation_scope", VALIDATION_SCOPES)):
            _require(
                getattr(self, name) in choices,
                name,
                f"expected one of {', '.join(choices)}, got {getattr(self, name)!r}",
            )
        _require(
            self.start == "random" or self.algorithm == "cmaes",
            "start",
            f"{self.start} needs the cmaes searcher (a GA genome is a seed chain from a "
            "random network)",
        )
        _require(
            self.algorithm != "cmaes" or self.ga.sigma >= MIN_CMA_SIGMA,
            "sigma",
            f"must be at least {MIN_CMA_SIGMA:g} with cmaes, got {self.ga.sigma!r}: pycma "
            f"divides by its step size, which overflows below "
            f"{cma_sigma_floor(self.ga.population):.3g} at population {self.ga.population}",
        )
        if self.algorithm != "ga":
            defaults = GAConfig()
            for name in GA_ONLY_FIELDS:
                _require(
                    getattr(self.ga, name) == getattr(defaults, name),
                    name,
                    f"applies to the GA only, not to {self.algorithm} (leave it at its "
                    f"default {getattr(defaults, name)!r})",
                )

    def training_episodes(self) -> int:
        """Most episodes one evolution runs, every one counted at its whole budget: each
        generation's population on every episode (racing runs fewer), and the validation
        of each generation's top individual and the final candidates."""
        return (
            self.generations * self.ga.population * self.episodes_per_eval
            + self.validation_episodes * self.validated_count()
        )

    def largest_batch(self) -> tuple[int, tuple[str, ...]]:
        """The most episodes one batch of an evolution holds (a whole generation in one
        world, as a sweep's job and a one-process run evaluate it) and the settings
        that size it."""
        generation = self.ga.population * self.episodes_per_eval
        if self.validation_episodes > generation:
            return self.validation_episodes, ("validation_episodes",)
        return generation, ("population", "episodes_per_eval")


@dataclass(frozen=True, kw_only=True)
class RunConfig(EvolveConfig):
    """Everything that decides the results of one ``python -m evolve`` run."""

    scenario: Scenario
    """The scenario every episode runs on."""
    heldout: int = bounded(100, Range(0, MAX_EPISODES))
    """Held-out episodes per policy in the final comparison (0: skip it)."""

    def validate(self) -> None:
        super().validate()
        check_ranges(self, RunConfig)
        _check_start(self.scenario, self.start)
        batch, factors = self.largest_batch()
        if self.heldout > batch:
            batch, factors = self.heldout, ("heldout",)
        episodes = self.training_episodes() + 2 * self.heldout  # the network and Strombom
        _check_budget(self.scenario, batch, factors, episodes, WORK_FACTORS)

    def identity(self) -> dict[str, Any]:
        """The settings a resumed run must share with its checkpoint (JSON-ready).

        ``algorithm`` appears only when it is not the GA, so a GA run's checkpoint (and a
        sweep's job spec) is what it was before CMA-ES existed and old ones resume: no
        ``algorithm`` key means the GA."""
        return {
            **({} if self.algorithm == "ga" else {"algorithm": self.algorithm}),
            "scenario": self.scenario.to_dict(),
            "population": self.ga.population,
            "truncation": self.ga.truncation,
            "elite": self.ga.elite,
            "sigma": self.ga.sigma,
            "seed": self.ga.seed,
            "episodes_per_eval": self.episodes_per_eval,
            "distance": self.distance,
            **self.protocol(),
            **self.variant(),
        }


def _check_start(scenario: Scenario, start: str) -> None:
    """:class:`ConfigError` naming ``start`` for a seeded start the network cannot take:
    Strombom's rule is one dog's.  With several dogs the shared network feeds each dog its
    own view (its own share's straggler, :mod:`shepherd2d.teams`), so the threshold network
    would be the coordinated team, not Strombom's rule for every dog; refused rather than
    started from something else than it says."""
    if start == "strombom" and scenario.n_dogs > 1:
        raise ConfigError(
            "start",
            f"strombom is one dog's rule; with {scenario.n_dogs} dogs the shared network "
            "takes each dog's own view, so it would start from the coordinated team, not "
            "from Strombom's rule (use --start random with several dogs)",
        )


WORK_FACTORS = ("generations", "population", "episodes_per_eval", "validation_episodes")
"""The settings a run's work grows with (besides the scenario's sizes)."""


def _check_budget(
    scenario: Scenario,
    batch: int,
    batch_factors: tuple[str, ...],
    episodes: int,
    work_factors: tuple[str, ...],
) -> None:
    """:class:`BudgetError` unless the largest batch (``batch`` episodes, sized by
    ``batch_factors``) and the whole work (``episodes`` episodes at the scenario's budget)
    stay within :mod:`shepherd2d.scenario.budget`'s bounds."""
    problem = batch_problem(batch, scenario.n_sheep, scenario.n_dogs)
    if problem is not None:
        raise BudgetError(batch_factors, problem)
    work = body_steps(episodes, scenario.max_steps, scenario.n_sheep, scenario.n_dogs)
    problem = work_problem(work)
    if problem is not None:
        raise BudgetError(work_factors, f"{episodes} episodes: {problem}")


def _check_levels(levels: tuple[float, ...]) -> None:
    """:class:`ConfigError` naming ``levels`` unless there are at most :data:`MAX_LEVELS`
    levels, each a number in [0, 1], no two on the same point of the 0.01 grid of
    :func:`run_seed` (they would share every run's seeds)."""
    if len(levels) > MAX_LEVELS:
        raise ConfigError(
            "levels", f"{len(levels)} levels, more than {MAX_LEVELS} (a 0.01 grid over [0, 1])"
        )
    seen: dict[int, float] = {}
    for level in levels:
        if isinstance(level, bool) or not isinstance(level, numbers.Real):
            raise ConfigError("levels", f"expected numbers in [0, 1], got {level!r}")
        problem = Range(0.0, 1.0).refusal(level)
        if problem is not None:
            raise ConfigError("levels", f"every level {problem}")
        key = round(100 * level)  # as run_seed rounds it
        if key in seen:
            raise ConfigError(
                "levels",
                f"{seen[key]:g} and {level:g} lie within {LEVEL_GRID:g} of each other: their "
                "runs would share their seeds",
            )
        seen[key] = level


def run_seed(base: int, level: float, run: int) -> int:
    """GA seed of (level, run): ``base + 1000 * round(100 * level) + run``.

    Depends on the level's value, not its position, so a run keeps its seed when the
    grid changes; distinct for runs < 1000 and levels on a 0.01 grid.
    """
    return int(base) + 1000 * round(100 * level) + int(run)


@dataclass(frozen=True, kw_only=True)
class SweepConfig(EvolveConfig):
    """The paper's experiment: R evolutions per noise level, then held-out comparisons.

    ``ga.seed`` is the sweep's base seed; run ``r`` at ``level`` evolves with
    :func:`run_seed` ``(ga.seed, level, r)``.
    """

    scenario: Scenario
    """Base scenario; each level replaces the swept noise."""
    sweep: str = "actuation"
    """``actuation`` or ``perception``: which noise the levels set."""
    levels: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(11))
    """The noise levels, each in [0, 1]."""
    runs: int = bounded(10, Range(1, MAX_RUNS))
    """GA runs per level."""
    eval_episodes: int = bounded(100, EPISODES)
    """Held-out episodes per policy, level (and run)."""
    policies: tuple[str, ...] = BASELINES
    """Hand-written policies evaluated beside the networks."""

    def validate(self) -> None:
        check_ranges(self, SweepConfig)
        _require(bool(self.levels), "levels", "no level given")
        _check_levels(self.levels)
        _require(
            self.sweep in SWEEPS,
            "sweep",
            f"expected one of {', '.join(SWEEPS)}, got {self.sweep!r}",
        )
        super().validate()
        _check_start(self.scenario, self.start)
        batch, factors = self.largest_batch()
        if self.eval_episodes > batch:
            batch, factors = self.eval_episodes, ("eval_episodes",)
        levels = len(self.levels)
        evaluations = levels * (len(self.policies) + self.runs) * self.eval_episodes
        episodes = levels * self.runs * self.training_episodes() + evaluations
        _check_budget(self.scenario, batch, factors, episodes, ("levels", "runs", *WORK_FACTORS))

    def scenario_at(self, level: float) -> Scenario:
        key = "actuation_noise" if self.sweep == "actuation" else "perception_noise"
        return self.scenario.replace(**{key: float(level)})

    def run_config(self, level: float, run: int) -> RunConfig:
        """The settings of run ``run`` at ``level`` (its held-out comparison is the sweep's)."""
        return RunConfig(
            scenario=self.scenario_at(level),
            ga=dataclasses.replace(self.ga, seed=run_seed(self.ga.seed, level, run)),
            algorithm=self.algorithm,
            generations=self.generations,
            episodes_per_eval=self.episodes_per_eval,
            distance=self.distance,
            **self.protocol(),
            start=self.start,
            validation_scope=self.validation_scope,
            heldout=0,
        )


# ---------------------------------------------------------------------- field documentation


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of a dataclass (and its bases), whitespace folded:
    the one description the command lines use as help."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        body = ast.parse(inspect.getsource(klass)).body[0]
        assert isinstance(body, ast.ClassDef)
        statements = body.body
        for node, after in itertools.pairwise(statements):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


__all__ = [
    "ALGORITHMS",
    "BASELINES",
    "DISTANCES",
    "GA_ONLY_FIELDS",
    "MAX_LEVELS",
    "MIN_CMA_SIGMA",
    "OPTIONAL_FIELDS",
    "PROTOCOL_FIELDS",
    "STARTS",
    "SWEEPS",
    "VALIDATION_SCOPES",
    "BudgetError",
    "ConfigError",
    "EvolveConfig",
    "FieldError",
    "GAConfig",
    "RunConfig",
    "SweepConfig",
    "bounded",
    "check_ranges",
    "cma_sigma_floor",
    "field_docs",
    "run_seed",
]
