"""The second searcher: CMA-ES (pycma, the ``cma`` package) on the network's weights.

The search vector is the policy network's 135 flattened weights (2 -> 12 -> 6 -> 3,
:func:`policies.mlp.flatten`); a genome is that vector as a list of floats (encoding
``"weights"`` of :mod:`evolve.core.problem`), so this module, like the GA, knows nothing
of networks: the initial mean ``x0`` comes from the caller
(:func:`evolve.core.problem.initial_weights`, the GA's first initial individual).

Settings (docs/MODEL.md, "CMA-ES"): popsize = ``GAConfig.population`` (pycma's own
default for 135 dimensions would be 4 + floor(3 ln 135) = 18), initial step size sigma0 =
``GAConfig.sigma`` (the GA's mutation standard deviation, so the first generation spreads
as far round x0 as one GA mutation, in units of the initialisation's
per-weight scales), C0 = diag(scales^2) with the caller's ``scales``
(:func:`policies.mlp.init_scales` for the network), every other pycma option at its default
(full covariance, active CMA, CSA step-size control; mirrored sampling below popsize 6).
Truncation and elite are the GA's alone (:data:`evolve.core.config.GA_ONLY_FIELDS`).

Maximisation.  The loop ranks a generation by a value to *maximise* (Eq. 14 fitness plus
10 per racing stage reached); pycma *minimises*, so it is told the negated values.
CMA-ES uses only their ranks, so "fitter or raced further" is all it sees.

Randomness is derived, as in the GA: generation g samples its offspring from
``Generator(PCG64(SeedSequence([seed, g, STREAM_OFFSPRING])))`` (pycma's ``randn``
option; numpy's global state is never seeded nor read, ``seed=nan``).  The state of a
run is therefore the values told so far: a resumed run rebuilds the ES by constructing it
with the same settings and replaying ask()/tell() (:meth:`CMAES.from_state`); no object
is pickled.  The checkpoint also keeps a SHA-256 of each generation's asked solutions and
the step size after each tell, and the replay must reproduce both bit for bit (a pycma
that samples differently is refused, never resumed into another run).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .config import ConfigError, GAConfig, cma_sigma_floor
from .ga import STREAM_OFFSPRING, derived_rng

Weights = list[float]
"""A CMA-ES genome: the network's weights."""


class ReplayError(ValueError):
    """A checkpoint's CMA-ES state that the replay does not reproduce (one line)."""


def solutions_digest(solutions: Sequence[np.ndarray]) -> str:
    """SHA-256 of a generation's solutions (little-endian float64, in ask order)."""
    data = np.ascontiguousarray(np.stack(solutions), dtype="<f8")
    return hashlib.sha256(data.tobytes()).hexdigest()


def es_state(es: Any) -> dict[str, Any]:
    """What determines a pycma ES's next generation besides the random numbers: mean,
    step size, covariance, evolution paths and counters (what the replay test compares)."""
    return {
        "mean": np.array(es.mean),
        "sigma": float(es.sigma),
        "C": np.array(es.sm.C),
        "pc": np.array(es.pc),
        "ps": np.array(es.adapt_sigma.ps),
        "countiter": int(es.countiter),
        "countevals": int(es.countevals),
    }


def one_blas_thread() -> Any:
    """A context in which BLAS/LAPACK run on one thread (threadpoolctl).  pycma's
    eigendecomposition of C goes through LAPACK, whose multi-threaded reductions sum in
    another order than the single-threaded ones: from a few hundred weights up, the same
    seed would sample other solutions on another machine, under another
    ``OPENBLAS_NUM_THREADS``, or when a checkpoint is replayed in a process set up
    otherwise."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


class CMAES:
    """Ask/tell searcher: pycma's CMA-ES, maximising the values it is told.

    ``generation`` (counted from 1) is the generation :meth:`ask` gives; :meth:`tell`
    takes its values (higher is better) and moves on.  ``told`` replays earlier
    generations (a checkpoint's), checked against ``asked`` digests and ``sigmas``;
    ``inject`` solutions open generation 1 as they are (pycma's forced injection)."""

    GENOME = "weights"
    """The key under which a run keeps this searcher's genomes."""

    def __init__(
        self,
        *,
        config: GAConfig,
        x0: np.ndarray,
        scales: np.ndarray | None = None,
        told: Sequence[Sequence[float]] = (),
        asked: Sequence[str] | None = None,
        sigmas: Sequence[float] | None = None,
        inject: Sequence[np.ndarray] = (),
    ) -> None:
        self.config = config
        self.x0 = np.array(x0, dtype=np.float64)
        self.scales = None if scales is None else np.array(scales, dtype=np.float64)
        """Per-coordinate initial scales (pycma's ``CMA_stds``), None for C0 = I."""
        self.generation = 1
        self.told: list[list[float]] = []
        """Every told generation's values (maximised), oldest first."""
        self.asked: list[str] = []
        """:func:`solutions_digest` of every told generation's solutions."""
        self.sigmas: list[float] = []
        """The step size after each tell."""
        self._rng: np.random.Generator | None = None
        self._pending: list[np.ndarray] | None = None
        import cma  # here, not at the top: importing pycma takes seconds, and GA runs need none

        with one_blas_thread():
            self.es = cma.CMAEvolutionStrategy(self.x0, config.sigma, self.options())
        # given solutions open generation 1 unchanged (force: not re-scaled as directions)
        self.es.inject([np.array(x, dtype=np.float64) for x in inject], force=True)
        for k, values in enumerate(told):
            self.ask()
            if asked is not None and self.asked_digest() != asked[k]:
                raise ReplayError(
                    f"cmaes: replaying generation {k + 1} does not reproduce its solutions "
                    f"(cma {cma.__version__} samples otherwise than the checkpoint's)"
                )
            self.tell(values)
            if sigmas is not None and self.sigmas[-1] != sigmas[k]:
                raise ReplayError(
                    f"cmaes: replaying generation {k + 1} gives step size {self.sigmas[-1]!r}, "
                    f"the checkpoint has {sigmas[k]!r}"
                )

    def options(self) -> dict[str, Any]:
        """pycma options: popsize, per-weight scales and randomness, silent, no files."""
        return {
            "popsize": self.config.population,
            # the network's first layer starts ~45x wider than the rest (init_scales): an
            # isotropic C0 would explore it 45x too finely
            **({} if self.scales is None else {"CMA_stds": self.scales.tolist()}),
            "seed": math.nan,  # pycma must neither seed nor use numpy's global generator
            "randn": self._randn,
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,  # no outcmaes/ files
        }

    def _randn(self, *shape: int) -> np.ndarray:
        """pycma's normal sampler: the current generation's derived stream."""
        if self._rng is None:  # pycma drew outside ask(): a change of pycma we must not hide
            raise RuntimeError("cmaes: pycma drew random numbers outside ask()")
        return self._rng.standard_normal(shape)

    def ask(self) -> list[Weights]:
        """The current generation's solutions (sampled once; copies as lists of floats)."""
        if self._pending is None:
            self._rng = derived_rng(self.config.seed, self.generation, STREAM_OFFSPRING)
            try:
                with one_blas_thread():
                    self._pending = [np.array(x, dtype=np.float64) for x in self.es.ask()]
            finally:
                self._rng = None
        return [[float(v) for v in x] for x in self._pending]

    def asked_digest(self) -> str:
        """:func:`solutions_digest` of the current generation's solutions."""
        self.ask()
        assert self._pending is not None
        return solutions_digest(self._pending)

    def tell(self, fitness: Sequence[float]) -> list[Weights]:
        """Update the ES with the current generation's values (higher is better; pycma is
        told their negatives); returns the next generation's solutions."""
        values = [float(v) for v in fitness]
        if len(values) != self.config.population:
            raise ValueError(
                f"fitness: expected {self.config.population} values, got {len(values)}"
            )
        if not all(math.isfinite(v) for v in values):
            raise ValueError("fitness: values must be finite")
        digest = self.asked_digest()
        assert self._pending is not None
        try:
            with one_blas_thread():
                self.es.tell(self._pending, [-v for v in values])
        except (AssertionError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            raise ConfigError(
                "sigma",
                f"pycma could not update its ES in generation {self.generation} "
                f"({type(exc).__name__}); these settings end there again (start from another "
                "sigma or seed)",
            ) from None
        self._check_step_size()
        self.told.append(values)
        self.asked.append(digest)
        self.sigmas.append(float(self.es.sigma))
        self._pending = None
        self.generation += 1
        return self.ask()

    def _check_step_size(self) -> None:
        """:class:`ConfigError` naming ``sigma`` when the ES can go no further: its step
        size fell to where pycma's update overflows (:func:`cma_sigma_floor`, with a margin
        of 2**10) or its mean left the weights a network can compute with.  The run's files
        keep the generation before; the same settings would end the same way again (the
        run is deterministic), so nothing advises resuming it."""
        from policies.mlp import MAX_WEIGHT  # here: the searcher imports no network module

        sigma = float(self.es.sigma)
        floor = cma_sigma_floor(self.config.population) * 2**10
        mean = np.asarray(self.es.mean, dtype=np.float64)
        if not (math.isfinite(sigma) and sigma >= floor):
            raise ConfigError(
                "sigma",
                f"CMA-ES's step size fell to {sigma:.3g} in generation {self.generation}, below "
                f"the {floor:.3g} pycma can compute with; these settings end there again "
                "(start from a larger sigma or another seed)",
            )
        if not (np.all(np.isfinite(mean)) and np.abs(mean).max() <= MAX_WEIGHT):
            raise ConfigError(
                "sigma",
                f"CMA-ES's mean left the weights a network can compute with (+-{MAX_WEIGHT:g}) "
                f"in generation {self.generation}; these settings end there again",
            )

    def state_dict(self) -> dict[str, Any]:
        """JSON-ready state: the next generation's number and what a replay needs."""
        import cma

        return {
            "generation": self.generation,
            "told": [list(v) for v in self.told],
            "asked_sha256": list(self.asked),
            "sigma": list(self.sigmas),
            "cma_version": cma.__version__,
        }

    @classmethod
    def from_state(
        cls,
        config: GAConfig,
        x0: np.ndarray,
        state: dict[str, Any],
        scales: np.ndarray | None = None,
        inject: Sequence[np.ndarray] = (),
    ) -> CMAES:
        """The searcher :meth:`state_dict` described, rebuilt by replay (:class:`ReplayError`
        if the replay differs; ValueError naming the field if the state is malformed)."""
        told, asked, sigmas = state["told"], state["asked_sha256"], state["sigma"]
        if not (isinstance(told, list) and isinstance(asked, list) and isinstance(sigmas, list)):
            raise ValueError("ga.told")
        if not len(told) == len(asked) == len(sigmas) == int(state["generation"]) - 1:
            raise ValueError("ga.generation")
        for values in told:
            if not (
                isinstance(values, list)
                and len(values) == config.population
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
            ):
                raise ValueError("ga.told")
        return cls(
            config=config,
            x0=x0,
            scales=scales,
            told=told,
            asked=asked,
            sigmas=sigmas,
            inject=inject,
        )


__all__ = ["CMAES", "ReplayError", "Weights", "es_state", "solutions_digest"]
