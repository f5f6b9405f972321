"""What a run shows while it evolves: a progress bar per generation (stderr) and one
summary line per generation, as observers of the loop (:class:`evolve.core.run.Observer`)."""

from __future__ import annotations

import statistics
import sys
from collections.abc import Callable, Sequence
from typing import Any

from ..core.problem import Evaluation
from ..core.run import Observer, RunState

ETA_WINDOW = 5
"""The ETA extrapolates the mean wall time of this many latest generations."""


class ProgressBar(Observer):
    """A tqdm bar on stderr over the evaluations of each generation (tqdm is imported only
    when a bar is shown).

    A generation is evaluated by racing (docs/MODEL.md, "Selection protocol"): stage s
    runs its survivors on the next few of the generation's episodes.  The bar counts the
    evaluations of every stage (``plan`` is :meth:`evolve.core.config.EvolveConfig.racing_plan`)
    and shows the stage and, among this stage's evaluations so far, the highest and the
    mean fitness on this stage's episodes (one line)::

        gen 3/20:  60%|######    | 21/35 [00:04<00:02, 5.1eval/s, stage 2/3,
        stage-max 1.4012, stage-mean 1.2230]

    These are not the generation line's ``best`` and ``mean`` (:class:`GenerationLines`:
    fitness over all the episodes an individual ran, ``best`` the top-ranked
    individual's), which exist only once the generation is ranked.  Without racing
    (``--racing-stages 1``) there is one stage, and at the end of the generation
    stage-max and stage-mean are the line's best and mean.
    """

    def __init__(self, *, plan: Sequence[tuple[int, int]], generations: int) -> None:
        self.stage_sizes = [alive for alive, _ in plan]
        """Evaluations per racing stage."""
        self.generations = generations
        self._bar: Any = None
        self._evaluated = 0
        self.stage = 0
        """The racing stage (from 0) of the latest evaluations."""
        self.stage_fitness: list[float] = []
        """The fitness of this stage's evaluations so far (on this stage's episodes)."""

    def on_generation_start(self, generation: int) -> None:
        from tqdm import tqdm

        self._evaluated = 0
        self.stage = 0
        self.stage_fitness = []
        self._bar = tqdm(
            total=sum(self.stage_sizes),
            desc=f"gen {generation}/{self.generations}",
            unit="eval",
            file=sys.stderr,
            leave=False,
            dynamic_ncols=True,
        )

    def _stage_of(self, evaluated: int) -> int:
        """The racing stage the evaluation after the first ``evaluated`` belongs to."""
        stage, end = 0, self.stage_sizes[0]
        while evaluated >= end and stage + 1 < len(self.stage_sizes):
            stage += 1
            end += self.stage_sizes[stage]
        return stage

    def on_chunk(self, evaluations: Sequence[Evaluation]) -> None:
        stage = self._stage_of(self._evaluated)
        if stage != self.stage:
            self.stage, self.stage_fitness = stage, []
        self._evaluated += len(evaluations)
        self.stage_fitness.extend(e.fitness for e in evaluations)
        if self._bar is not None:
            self._bar.update(len(evaluations))
            self._bar.set_postfix_str(self.postfix())

    def postfix(self) -> str:
        """``stage S/N, stage-max X, stage-mean Y``: what the bar shows after its count."""
        return (
            f"stage {self.stage + 1}/{len(self.stage_sizes)}, "
            f"stage-max {max(self.stage_fitness):.4f}, "
            f"stage-mean {statistics.fmean(self.stage_fitness):.4f}"
        )

    def on_evaluation_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class GenerationLines(Observer):
    """One line per generation through ``echo``, its history record (``history.csv``; the
    example is one line)::

        gen   3/20  best 1.4012  mean 1.1021  median 1.1500  worst 0.7012  best-so-far
        1.4012  best success 90%  2.9 s  (ETA 49 s)

    ``best``, ``mean``, ``median`` and ``worst`` are the generation's training fitness
    (Eq. 14, each individual's mean over the episodes it ran; ``best`` is the top-ranked
    individual's, which ran every stage of the race), ``best-so-far`` the highest ``best``
    of the run so far, ``best success`` the training success rate of the network the run
    would return now (the generation's top individual, or with validation the best
    validated candidate so far), then the generation's wall time and the ETA of the
    generations left."""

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
