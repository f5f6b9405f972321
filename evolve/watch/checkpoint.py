"""The run folder's files that a resume rebuilds the run from, written each generation.

Files in the run folder (each written atomically, so an interruption never leaves half
a file):

- ``checkpoint`` -- JSON: the run's settings, the searcher's state, the number of
  generations done, the best individual and the history.  Written after every
  generation; a resume continues from it.  No random-generator state needs saving:
  every draw comes from ``SeedSequence([seed, generation, stream])`` (see :mod:`evolve.core.ga`).
  The GA's state is the next generation's chains.  CMA-ES's (``--algorithm cmaes``,
  recorded as ``config.algorithm``; a GA checkpoint has no such key) is the values told so
  far, with a digest of every generation's solutions and the step size after each tell: a
  resume rebuilds pycma's ES by replaying them (:class:`evolve.core.cmaes.CMAES`), nothing
  is pickled.  A GA individual is recorded by its ``chain``, a CMA-ES one by its
  ``weights`` (135 floats, exact in JSON).
- ``best.pt`` -- the fittest individual of the last finished generation, with metadata.
- ``history.csv`` -- generation, best, mean, median, worst, best_so_far (training fitness),
  episodes (training episodes run), top_validation, top_validation_success (the generation's
  top individual on the validation episodes; empty without validation), seconds.

(:mod:`evolve.watch.report` adds ``convergence.png``, ``heldout.json`` and the video at the end.)

Resuming gives the same ``checkpoint`` population, ``history.csv`` and ``best.pt`` as an
uninterrupted run, except for the ``seconds`` column (wall time of each generation),
which is kept from the run that measured it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from policies.policy_file import policy_bytes
from shepherd2d.fileio import (
    format_problem,
    signals_deferred,
    write_files_atomic,
    write_text_atomic,
)

from ..core.cmaes import ReplayError
from ..core.config import RunConfig
from ..core.problem import ENCODINGS, entry_weights
from ..core.run import Observer, RunState, make_searcher

CHECKPOINT_FORMAT = "shepherd2d-evolve-checkpoint"
CHECKPOINT_VERSION = 2
HISTORY_COLUMNS = (
    "generation",
    "best",
    "mean",
    "median",
    "worst",
    "best_so_far",
    "episodes",
    "top_validation",
    "top_validation_success",
    "seconds",
)
OPTIONAL_COLUMNS = ("top_validation", "top_validation_success")
"""History values that are empty (None) when the run validates nothing."""


class CheckpointError(ValueError):
    """A checkpoint cannot be resumed (missing, corrupt, or from other settings); the
    message is one line naming the file."""


def first_difference(old: Any, new: Any, path: str = "") -> str | None:
    """The dotted path of the first field where two JSON-like values differ, or None."""
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new), key=str):
            sub = f"{path}.{key}" if path else str(key)
            if key not in old or key not in new:
                return sub
            found = first_difference(old[key], new[key], sub)
            if found:
                return found
        return None
    return None if old == new else (path or "value")


def lookup_path(data: Any, path: str) -> Any:
    """The value at a dotted path of :func:`first_difference` (``"(absent)"`` if none)."""
    for key in path.split("."):
        if not isinstance(data, dict) or key not in data:
            return "(absent)"
        data = data[key]
    return data


def save_checkpoint(path: Path, config: RunConfig, state: RunState) -> None:
    """Write the state atomically, with the settings a resume must repeat."""
    write_text_atomic(path, checkpoint_text(config, state))


def checkpoint_text(config: RunConfig, state: RunState) -> str:
    """The checkpoint file's text: the state and the settings a resume must repeat."""
    from shepherd2d import __version__

    data = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "shepherd2d_version": __version__,
        "config": config.identity(),
        "generations": config.generations,
        "completed": state.completed,
        "ga": state.ga.state_dict(),
        "rng": {
            "scheme": "numpy Generator(PCG64(SeedSequence([seed, generation, stream]))); "
            + (
                "streams: 0 initial population, 1 episode seeds, 2 offspring"
                if config.algorithm == "ga"
                else "streams: 0 initial mean (the GA's first individual), 1 episode seeds, "
                "2 pycma's normal samples of the generation"
            ),
            "seed": config.ga.seed,
            "next_generation": state.ga.generation,
        },
        "best": state.best,
        "archive": state.archive,
        "final": state.final,
        "history": state.history,
    }
    return json.dumps(data, indent=1, allow_nan=False) + "\n"


def load_checkpoint(path: Path, config: RunConfig) -> RunState:
    """The state in ``path``; :class:`CheckpointError` if unreadable, corrupt or made by
    another run."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint to resume") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint ({exc})") from None
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise CheckpointError(f"{path}: corrupt checkpoint (not JSON: {exc})") from None
    problem = format_problem(
        data,
        marker=CHECKPOINT_FORMAT,
        version=CHECKPOINT_VERSION,
        what="shepherd2d evolve checkpoint",
    )
    if problem is not None:
        raise CheckpointError(f"{path}: {problem}")
    stored = data.get("config")
    made_with = stored.get("algorithm", "ga") if isinstance(stored, dict) else None
    if made_with is not None and made_with != config.algorithm:
        raise CheckpointError(
            f"{path}: checkpoint was made with --algorithm {made_with}, this command gives "
            f"--algorithm {config.algorithm} (resume with the same --algorithm)"
        )
    diff = first_difference(stored, config.identity())
    if diff is not None:
        raise CheckpointError(
            f"{path}: checkpoint was made with {diff}={lookup_path(stored, diff)!r}, this command "
            f"gives {lookup_path(config.identity(), diff)!r} (resume with the same settings)"
        )
    try:
        completed = data["completed"]
        ga_state = data["ga"]
        history = data["history"]
        best = data["best"]
        if not (isinstance(completed, int) and completed >= 0):
            raise ValueError("completed")
        if not (isinstance(history, list) and len(history) == completed):
            raise ValueError("history")
        for row in history:
            if not isinstance(row, dict) or set(row) != set(HISTORY_COLUMNS):
                raise ValueError("history row")
            for key in HISTORY_COLUMNS:
                value = row[key]
                if value is None and key in OPTIONAL_COLUMNS:
                    continue
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ValueError(f"history {key}")
                if not math.isfinite(value):
                    raise ValueError(f"history {key}")
        if ga_state.get("generation") != completed + 1:
            raise ValueError("ga.generation")
        if config.algorithm == "ga":
            population = ga_state["population"]
            if not isinstance(population, list):
                raise ValueError("ga.population")
            for chain in population:
                if not (isinstance(chain, list) and chain and all(_seed(s) for s in chain)):
                    raise ValueError("ga.population chain")
        key = ENCODINGS[config.algorithm]
        genome_ok = _seed if key == "chain" else _number
        if completed > 0:
            keys = {key, "fitness", "generation", "success_rate", "mean_steps", "episode_seeds"}
            if not (
                isinstance(best, dict)
                and keys <= set(best)
                and isinstance(best[key], list)
                and best[key]
                and all(genome_ok(s) for s in best[key])
                and isinstance(best["fitness"], (int, float))
            ):
                raise ValueError("best")
        ga = make_searcher(config, ga_state)
    except ReplayError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CheckpointError(f"{path}: corrupt checkpoint (bad field {exc})") from None
    lists = {}
    for key in ("archive", "final"):
        value = data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(e, dict) for e in value):
            raise CheckpointError(f"{path}: corrupt checkpoint (bad field {key})")
        lists[key] = value
    return RunState(ga=ga, completed=completed, history=history, best=best, **lists)


def _seed(value: Any) -> bool:
    """A chain seed: a whole number >= 0 (not a bool)."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _number(value: Any) -> bool:
    """A finite weight (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def history_csv(history: list[dict[str, float]]) -> str:
    """``history.csv``: floats as ``repr`` so the file keeps every bit of the values."""

    def cell(column: str, value: Any) -> str:
        if value is None:
            return ""
        return str(int(value)) if column in ("generation", "episodes") else repr(value)

    lines = [",".join(HISTORY_COLUMNS)]
    for row in history:
        lines.append(",".join(cell(c, row[c]) for c in HISTORY_COLUMNS))
    return "\n".join(lines) + "\n"


def best_metadata(config: RunConfig, best: dict[str, Any]) -> dict[str, Any]:
    """What a policy file records of the run that made it (enough to repeat the run)."""
    sc = config.scenario
    return {
        "noise": {
            "actuation": sc.actuation_noise,
            "perception": sc.perception_noise,
            "model": sc.model.noise_model,
        },
        "seed": config.ga.seed,
        "fitness": best["fitness"],
        "fitness_definition": f"Eq. 14: 2 - D/MaxD - t/MaxE, D = {config.distance} GCM-goal "
        f"distance, mean over {config.episodes_per_eval} episodes",
        "generation": best["generation"],
        "success_rate": best["success_rate"],
        "episode_seeds": best["episode_seeds"],
        "selection": (
            f"racing in {config.racing_stages} stage(s) of {list(config.racing_counts())} "
            "episodes; "
            + (
                f"chosen on {config.validation_episodes} validation episodes (seeds from "
                "2*10^9) among "
                + ("the seeded start's network, " if config.start != "random" else "")
                + ("each generation's top and " if config.validation_scope == "generations" else "")
                + f"the final generation's top {config.validation_candidates}"
                if config.validation_episodes > 0
                else "the last generation's fittest"
            )
        ),
        **_searcher_metadata(config, best),
        "scenario": sc.to_dict(),
        "dogs": sc.n_dogs,
        "trained_by": "python -m evolve",
    } | (
        {
            "validation": {
                "episodes": config.validation_episodes,
                "fitness": best["validation_fitness"],
                "success_rate": best["validation_success_rate"],
                "mean_steps": best["validation_mean_steps"],
            },
            "flagged": best["flagged"],
        }
        if "validation_fitness" in best
        else {}
    )


def _searcher_metadata(config: RunConfig, best: dict[str, Any]) -> dict[str, Any]:
    """What a policy file records of the searcher: a GA's chain, sigma and settings (as
    before CMA-ES existed), or ``algorithm: cmaes`` and pycma's settings (the weights are
    the file's tensors)."""
    if config.algorithm == "ga":
        return {
            "chain": best["chain"],
            "sigma": config.ga.sigma,
            "ga": {
                "population": config.ga.population,
                "truncation": config.ga.truncation,
                "elite": config.ga.elite,
                "episodes_per_eval": config.episodes_per_eval,
                "distance": config.distance,
                **config.protocol(),
            },
        }
    import cma

    return {
        "algorithm": config.algorithm,
        "cmaes": {
            "popsize": config.ga.population,
            "sigma0": config.ga.sigma,
            "x0": (
                "Strombom's rule as the network (evolve.core.problem.strombom_weights)"
                if config.start == "strombom"
                else "the GA's first initial individual of the seed (evolve.core.problem."
                "initial_weights)"
            ),
            "cma_version": cma.__version__,
            "episodes_per_eval": config.episodes_per_eval,
            "distance": config.distance,
            **config.protocol(),
            **config.variant(),
        },
    }


RUN_FILES = ("best.pt", "history.csv", "checkpoint")
"""The files :class:`RunFiles` writes after every generation."""


class RunFiles(Observer):
    """Writes ``best.pt``, ``history.csv`` and ``checkpoint`` in ``out_dir`` after every
    generation, so an interrupted run loses at most the generation it was in.

    :attr:`saved` is the number of generations those files hold, so a stop reports only
    what is on disk: ``saved`` is the generations of the checkpoint resumed from (0 for a
    fresh run) until a generation's files are written."""

    def __init__(self, out_dir: Path, config: RunConfig, *, saved: int = 0) -> None:
        self.out_dir = out_dir
        self.config = config
        self.saved = saved
        """Generations finished and on disk."""

    def on_generation(self, state: RunState, record: dict[str, float]) -> None:
        self.write(state)

    def write(self, state: RunState) -> None:
        """The three files from ``state`` (whose best individual must exist): each is
        written to a temporary file first and all three are renamed only once every one
        is written, so a failed write (a full disk) or a stop leaves the previous
        generation's three files, never a mix."""
        assert state.best is not None
        weights = entry_weights(state.best, self.config.ga.sigma)
        files: dict[Path, str | bytes] = {
            self.out_dir / "best.pt": policy_bytes(weights, best_metadata(self.config, state.best)),
            self.out_dir / "history.csv": history_csv(state.history),
            self.out_dir / "checkpoint": checkpoint_text(self.config, state),
        }
        with signals_deferred():  # all three describe the same generation, or none does
            write_files_atomic(files)
            self.saved = state.completed  # inside: a held Ctrl-C lands after this


__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "HISTORY_COLUMNS",
    "RUN_FILES",
    "CheckpointError",
    "RunFiles",
    "best_metadata",
    "checkpoint_text",
    "first_difference",
    "history_csv",
    "load_checkpoint",
    "lookup_path",
    "save_checkpoint",
]
