"""What a run shows while it evolves: a progress bar per generation and one summary line
per generation, as observers of the loop (:class:`evolve.run.Observer`)."""

from __future__ import annotations

import statistics
import sys
from collections.abc import Callable, Sequence
from typing import Any

from .problem import Evaluation
from .run import Observer, RunState

ETA_WINDOW = 5
"""The ETA extrapolates the mean wall time of this many latest generations."""


class ProgressBar(Observer):
    """A tqdm bar on stderr over the individuals of each generation, with the best and
    mean fitness so far (tqdm is imported only when a bar is shown)."""

    def __init__(self, *, population: int, generations: int) -> None:
        self.population = population
        self.generations = generations
        self._bar: Any = None
        self._done: list[float] = []

    def on_generation_start(self, generation: int) -> None:
        from tqdm import tqdm

        self._done = []
        self._bar = tqdm(
            total=self.population,
            desc=f"gen {generation}/{self.generations}",
            unit="eval",
            file=sys.stderr,
            leave=False,
            dynamic_ncols=True,
        )

    def on_chunk(self, evaluations: Sequence[Evaluation]) -> None:
        self._done.extend(e.fitness for e in evaluations)
        if self._bar is not None:
            self._bar.update(len(evaluations))
            self._bar.set_postfix(
                best=f"{max(self._done):.4f}", mean=f"{statistics.fmean(self._done):.4f}"
            )

    def on_evaluation_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class GenerationLines(Observer):
    """One line per generation (best, mean, median, worst, best so far, the best's success
    rate, wall time and an ETA) through ``echo``."""

    def __init__(self, *, generations: int, echo: Callable[[str], None]) -> None:
        self.generations = generations
        self.echo = echo

    def on_generation(self, state: RunState, record: dict[str, float]) -> None:
        assert state.best is not None
        self.echo(
            f"gen {record['generation']:>3}/{self.generations}  best {record['best']:.4f}  "
            f"mean {record['mean']:.4f}  median {record['median']:.4f}  worst "
            f"{record['worst']:.4f}  best-so-far {record['best_so_far']:.4f}  best success "
            f"{state.best['success_rate']:.0%}  {record['seconds']:.1f} s{self._eta(state)}"
        )

    def _eta(self, state: RunState) -> str:
        left = self.generations - state.completed
        if left <= 0:
            return ""
        per = statistics.fmean(r["seconds"] for r in state.history[-ETA_WINDOW:])
        return f"  (ETA {left * per:.0f} s)"


def print_line(line: str) -> None:
    """Echo to stdout at once (a run's lines interleave with progress bars on stderr)."""
    print(line, flush=True)


__all__ = ["ETA_WINDOW", "GenerationLines", "ProgressBar", "print_line"]
