"""Every setting of an evolution run and of a sweep, in one place.

The frozen dataclasses below are the single source of the settings' names, defaults and
meanings: the command lines build their options from these fields (flag = field name
with dashes, help = the field's docstring, default = the field's default), so nothing is
written twice.  A config checks itself when it is made; an impossible value raises
:class:`ConfigError` naming the *field* (``population: must be at least 2, got 1``),
never a command-line flag -- the command lines translate field names into flags.

- :class:`GAConfig` -- Algorithm 1 itself (the searcher in :mod:`evolve.core.ga`).
- :class:`EvolveConfig` -- one evolution: the GA, how long, how fitness is measured.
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
from dataclasses import dataclass, field
from functools import cache
from typing import Any

from shepherd2d.scenario import Scenario

DISTANCES = ("final", "mean")
"""What D of Eq. 14 may be: the final GCM-goal distance or its episode mean."""
SWEEPS = ("actuation", "perception")
"""Which noise a sweep's levels set."""
BASELINES = ("strombom", "cadsheep")
PROTOCOL_FIELDS = ("racing_stages", "validation_episodes", "validation_candidates")
"""The :class:`EvolveConfig` fields of the selection protocol."""
"""The hand-written policies a sweep compares the networks with."""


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


def _require(ok: bool, name: str, detail: str) -> None:
    if not ok:
        raise ConfigError(name, detail)


@dataclass(frozen=True, kw_only=True)
class GAConfig:
    """Settings of Algorithm 1: the searcher's whole world."""

    population: int = 20
    """M individuals per generation."""
    truncation: float = 0.5
    """Fraction of the fittest (after sorting) that may parent offspring."""
    elite: int = 1
    """E fittest individuals carried unchanged into the next generation."""
    sigma: float = math.sqrt(0.1)
    """Mutation standard deviation (the paper's 'variance 0.1' is sigma = sqrt(0.1))."""
    seed: int = 0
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
        _require(self.population >= 2, "population", f"must be at least 2, got {self.population}")
        _require(
            0.0 < self.truncation <= 1.0, "truncation", f"must lie in (0, 1], got {self.truncation}"
        )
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
        _require(
            math.isfinite(self.sigma) and self.sigma > 0,
            "sigma",
            f"must be a positive number, got {self.sigma}",
        )
        _require(self.seed >= 0, "seed", f"must be >= 0, got {self.seed}")


@dataclass(frozen=True, kw_only=True)
class EvolveConfig:
    """One evolution, whatever the scenario: the GA, its length and its fitness measure."""

    ga: GAConfig = field(default_factory=GAConfig)
    """The searcher's settings."""
    generations: int = 20
    """G generations."""
    episodes_per_eval: int = 10
    """Episodes per fitness evaluation, the same seeds for every individual of a
    generation."""
    distance: str = field(default="final", metadata={"choices": DISTANCES})
    """D in Eq. 14: the final GCM-goal distance, or its mean over the episode."""
    racing_stages: int = 3
    """Racing within a generation (docs/MODEL.md, "Selection protocol"): stage s runs its
    survivors up to ceil(E / 2^(S-1-s)) of the E episodes, the better half goes on; 1: every
    individual runs all E (the paper's protocol)."""
    validation_episodes: int = 50
    """Validation episodes (seeds from 2*10^9) on which the run's returned network is chosen
    among each generation's top individual and the final generation's top candidates; 0:
    the last generation's fittest, as in the paper."""
    validation_candidates: int = 3
    """How many of the final generation's top-ranked individuals are validated at the end
    (at most the population)."""

    def __post_init__(self) -> None:
        self.validate()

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
        _require(
            self.generations >= 1, "generations", f"must be at least 1, got {self.generations}"
        )
        _require(
            self.episodes_per_eval >= 1,
            "episodes_per_eval",
            f"must be at least 1, got {self.episodes_per_eval}",
        )
        _require(
            self.distance in DISTANCES,
            "distance",
            f"expected one of {', '.join(DISTANCES)}, got {self.distance!r}",
        )
        _require(
            1 <= self.racing_stages <= 10,
            "racing_stages",
            f"must lie in 1..10, got {self.racing_stages}",
        )
        _require(
            0 <= self.validation_episodes <= 1_000_000,
            "validation_episodes",
            f"must lie in 0..1000000, got {self.validation_episodes}",
        )
        _require(
            1 <= self.validation_candidates <= 1000,
            "validation_candidates",
            f"must lie in 1..1000, got {self.validation_candidates}",
        )


@dataclass(frozen=True, kw_only=True)
class RunConfig(EvolveConfig):
    """Everything that decides the results of one ``python -m evolve`` run."""

    scenario: Scenario
    """The scenario every episode runs on."""
    heldout: int = 100
    """Held-out episodes per policy in the final comparison (0: skip it)."""

    def validate(self) -> None:
        super().validate()
        _require(self.heldout >= 0, "heldout", f"must be >= 0, got {self.heldout}")

    def identity(self) -> dict[str, Any]:
        """The settings a resumed run must share with its checkpoint (JSON-ready)."""
        return {
            "scenario": self.scenario.to_dict(),
            "population": self.ga.population,
            "truncation": self.ga.truncation,
            "elite": self.ga.elite,
            "sigma": self.ga.sigma,
            "seed": self.ga.seed,
            "episodes_per_eval": self.episodes_per_eval,
            "distance": self.distance,
            **self.protocol(),
        }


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
    runs: int = 10
    """GA runs per level."""
    eval_episodes: int = 100
    """Held-out episodes per policy, level (and run)."""
    policies: tuple[str, ...] = BASELINES
    """Hand-written policies evaluated beside the networks."""

    def validate(self) -> None:
        _require(self.runs >= 1, "runs", f"must be at least 1, got {self.runs}")
        _require(
            self.eval_episodes >= 1,
            "eval_episodes",
            f"must be at least 1, got {self.eval_episodes}",
        )
        _require(
            self.episodes_per_eval >= 1,
            "episodes_per_eval",
            f"must be at least 1, got {self.episodes_per_eval}",
        )
        _require(self.ga.seed >= 0, "seed", f"must be >= 0, got {self.ga.seed}")
        _require(bool(self.levels), "levels", "no level given")
        _require(
            self.sweep in SWEEPS,
            "sweep",
            f"expected one of {', '.join(SWEEPS)}, got {self.sweep!r}",
        )
        super().validate()

    def scenario_at(self, level: float) -> Scenario:
        key = "actuation_noise" if self.sweep == "actuation" else "perception_noise"
        return self.scenario.replace(**{key: float(level)})

    def run_config(self, level: float, run: int) -> RunConfig:
        """The settings of run ``run`` at ``level`` (its held-out comparison is the sweep's)."""
        return RunConfig(
            scenario=self.scenario_at(level),
            ga=dataclasses.replace(self.ga, seed=run_seed(self.ga.seed, level, run)),
            generations=self.generations,
            episodes_per_eval=self.episodes_per_eval,
            distance=self.distance,
            **self.protocol(),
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
    "BASELINES",
    "DISTANCES",
    "PROTOCOL_FIELDS",
    "SWEEPS",
    "ConfigError",
    "EvolveConfig",
    "FieldError",
    "GAConfig",
    "RunConfig",
    "SweepConfig",
    "field_docs",
    "run_seed",
]
