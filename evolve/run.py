"""One evolution run: the generation loop, its checkpoint and its output files.

Files in the run folder (each written atomically, so an interruption never leaves half
a file):

- ``checkpoint`` -- JSON: the run's settings, the next generation's chains, the number of
  generations done, the best individual and the history.  Written after every
  generation; ``--resume`` continues from it.  No random-generator state needs saving:
  every draw comes from ``SeedSequence([seed, generation, stream])`` (see :mod:`evolve.ga`).
- ``best.pt`` -- the fittest individual of the last finished generation, with metadata.
- ``history.csv`` -- generation, best, mean, median, worst, best_so_far, seconds.
- ``convergence.png`` -- fitness over generations.
- ``heldout.json`` -- the final comparison with Strombom on held-out seeds.
- ``best-vs-strombom.mp4`` -- the best policy beside Strombom on a held-out seed.

Resuming gives the same ``checkpoint`` population, ``history.csv`` and ``best.pt`` as an
uninterrupted run, except for the ``seconds`` column (wall time of each generation),
which is kept from the run that measured it.

Held-out seeds are ``10**9, 10**9 + 1, ...``: training episode seeds are drawn below
``10**9``, and every run (any noise level, any run seed) is compared on the same held-out
episodes.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shepherd2d.fileio import atomic_path, write_text_atomic
from shepherd2d.scenario import Scenario

from .backends import Backend
from .ga import TRAIN_SEED_LIMIT, GAConfig, GeneticAlgorithm, episode_seeds, replay_chain
from .problem import (
    EpisodesTask,
    Evaluation,
    ShepherdProblem,
    metrics_fitness,
    run_episodes_task,
    split,
)

CHECKPOINT_FORMAT = "shepherd2d-evolve-checkpoint"
CHECKPOINT_VERSION = 1
HISTORY_COLUMNS = ("generation", "best", "mean", "median", "worst", "best_so_far", "seconds")
HELDOUT_BASE = TRAIN_SEED_LIMIT
"""First held-out seed (10**9)."""
VIDEO_NAME = "best-vs-strombom.mp4"
VIDEO_EVERY = 4
"""Video frame every this many steps (a 2000-step episode: 500 frames, 17 s at 30 fps)."""


class EvolveError(ValueError):
    """Bad input for a run (options, output folder, checkpoint); the message is one line."""


@dataclass(frozen=True)
class RunConfig:
    """Everything that decides a run's results (and how far it goes)."""

    scenario: Scenario
    ga: GAConfig = field(default_factory=GAConfig)
    generations: int = 20
    episodes_per_eval: int = 10
    distance: str = "final"
    heldout: int = 100
    """Held-out episodes per policy in the final comparison (0: skip it)."""

    def validate(self) -> None:
        try:
            self.ga.validate()
        except ValueError as exc:
            raise EvolveError(str(exc)) from None
        if self.generations < 1:
            raise EvolveError(f"--generations: must be at least 1, got {self.generations}")
        if self.episodes_per_eval < 1:
            raise EvolveError(
                f"--episodes-per-eval: must be at least 1, got {self.episodes_per_eval}"
            )
        if self.distance not in ("final", "mean"):
            raise EvolveError(f"--distance: expected final or mean, got {self.distance!r}")
        if self.heldout < 0:
            raise EvolveError(f"--heldout: must be >= 0, got {self.heldout}")

    def identity(self) -> dict[str, Any]:
        """The settings a resumed run must share with the checkpoint (JSON-ready)."""
        return {
            "scenario": self.scenario.to_dict(),
            "population": self.ga.population,
            "truncation": self.ga.truncation,
            "elite": self.ga.elite,
            "sigma": self.ga.sigma,
            "seed": self.ga.seed,
            "episodes_per_eval": self.episodes_per_eval,
            "distance": self.distance,
        }


@dataclass
class RunState:
    """Progress of a run: what the checkpoint holds."""

    ga: GeneticAlgorithm
    completed: int = 0
    history: list[dict[str, float]] = field(default_factory=list)
    best: dict[str, Any] | None = None


def _first_difference(old: Any, new: Any, path: str = "") -> str | None:
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new), key=str):
            sub = f"{path}.{key}" if path else str(key)
            if key not in old or key not in new:
                return sub
            found = _first_difference(old[key], new[key], sub)
            if found:
                return found
        return None
    return None if old == new else (path or "value")


def _lookup(data: Any, path: str) -> Any:
    for key in path.split("."):
        if not isinstance(data, dict) or key not in data:
            return "(absent)"
        data = data[key]
    return data


def save_checkpoint(path: Path, config: RunConfig, state: RunState) -> None:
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
            "streams: 0 initial population, 1 episode seeds, 2 offspring",
            "seed": config.ga.seed,
            "next_generation": state.ga.generation,
        },
        "best": state.best,
        "history": state.history,
    }
    write_text_atomic(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def load_checkpoint(path: Path, config: RunConfig) -> RunState:
    """The state in ``path``; :class:`EvolveError` if unreadable, corrupt or from another run."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise EvolveError(f"{path}: no checkpoint to resume (run without --resume)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise EvolveError(f"{path}: cannot read checkpoint ({exc})") from None
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise EvolveError(f"{path}: corrupt checkpoint (not JSON: {exc})") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise EvolveError(f"{path}: not an evolve checkpoint")
    if data.get("format_version") != CHECKPOINT_VERSION:
        raise EvolveError(
            f"{path}: checkpoint version {data.get('format_version')!r}, "
            f"this version reads {CHECKPOINT_VERSION}"
        )
    stored = data.get("config")
    diff = _first_difference(stored, config.identity())
    if diff is not None:
        raise EvolveError(
            f"{path}: checkpoint was made with {diff}={_lookup(stored, diff)!r}, this command "
            f"gives {_lookup(config.identity(), diff)!r} (resume with the same options)"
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
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ValueError(f"history {key}")
                if not math.isfinite(value):
                    raise ValueError(f"history {key}")
        if ga_state.get("generation") != completed + 1:
            raise ValueError("ga.generation")
        population = ga_state["population"]
        if not isinstance(population, list):
            raise ValueError("ga.population")
        for chain in population:
            if not (
                isinstance(chain, list)
                and chain
                and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in chain)
            ):
                raise ValueError("ga.population chain")
        if completed > 0:
            keys = {"chain", "fitness", "generation", "success_rate", "mean_steps", "episode_seeds"}
            if not (
                isinstance(best, dict)
                and keys <= set(best)
                and isinstance(best["chain"], list)
                and best["chain"]
                and all(isinstance(s, int) and s >= 0 for s in best["chain"])
                and isinstance(best["fitness"], (int, float))
            ):
                raise ValueError("best")
        ga = GeneticAlgorithm.from_state(config.ga, ga_state)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise EvolveError(f"{path}: corrupt checkpoint (bad field {exc})") from None
    return RunState(ga=ga, completed=completed, history=history, best=best)


def history_csv(history: list[dict[str, float]]) -> str:
    lines = [",".join(HISTORY_COLUMNS)]
    for row in history:
        lines.append(
            ",".join(
                repr(row[c]) if c != "generation" else str(int(row[c])) for c in HISTORY_COLUMNS
            )
        )
    return "\n".join(lines) + "\n"


def plot_convergence(path: Path, history: list[dict[str, float]], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    gens = [r["generation"] for r in history]
    fig, ax = plt.subplots(figsize=(7.6, 4.0), dpi=100)
    ax.fill_between(
        gens,
        [r["worst"] for r in history],
        [r["best"] for r in history],
        color="tab:blue",
        alpha=0.15,
        label="worst..best",
    )
    ax.plot(gens, [r["best"] for r in history], "o-", color="tab:blue", label="best")
    ax.plot(gens, [r["mean"] for r in history], "s--", color="tab:orange", label="mean")
    ax.plot(gens, [r["median"] for r in history], ":", color="tab:green", label="median")
    ax.plot(
        gens, [r["best_so_far"] for r in history], "-", color="black", lw=1, label="best so far"
    )
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (Eq. 14)")
    ax.set_title(title, fontsize=10)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)


def best_metadata(config: RunConfig, best: dict[str, Any]) -> dict[str, Any]:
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
        "chain": best["chain"],
        "sigma": config.ga.sigma,
        "ga": {
            "population": config.ga.population,
            "truncation": config.ga.truncation,
            "elite": config.ga.elite,
            "episodes_per_eval": config.episodes_per_eval,
            "distance": config.distance,
        },
        "scenario": sc.to_dict(),
        "trained_by": "python -m evolve",
    }


class Evolution:
    """Runs Algorithm 1 on a :class:`ShepherdProblem` through a backend.

    With ``out_dir`` None nothing is written (benchmarks, tests of the loop itself).
    ``echo`` gets the per-generation summary lines (stdout by default).
    """

    def __init__(
        self,
        config: RunConfig,
        backend: Backend,
        *,
        out_dir: Path | None = None,
        state: RunState | None = None,
        progress: bool = True,
        echo: Callable[[str], None] | None = None,
    ) -> None:
        config.validate()
        self.config = config
        self.backend = backend
        self.out_dir = out_dir
        self.state = state or RunState(ga=GeneticAlgorithm(config.ga))
        self.progress = progress
        self.echo = echo or (lambda line: print(line, flush=True))
        self.problem = ShepherdProblem(
            config.scenario,
            sigma=config.ga.sigma,
            episodes_per_eval=config.episodes_per_eval,
            distance=config.distance,
        )
        self.last_evaluations: list[Evaluation] = []
        """Per-individual results of the last generation, in population order."""
        self.episodes_run = 0
        """Episodes simulated by this object (training and held-out)."""
        self.env_steps = 0
        """Training env-steps (one episode advanced one step) simulated by this object."""

    # ------------------------------------------------------------------ training

    def run_generation(self) -> dict[str, float]:
        """Evaluate the current population, record it, and move the searcher on."""
        cfg, st = self.config, self.state
        g = st.ga.generation
        chains = st.ga.ask()
        seeds = episode_seeds(cfg.ga.seed, g, cfg.episodes_per_eval)
        start = time.perf_counter()
        bar = self._bar(g)
        done: list[float] = []

        def on_progress(part: list[Evaluation]) -> None:
            done.extend(e.fitness for e in part)
            if bar is not None:
                bar.update(len(part))
                bar.set_postfix(best=f"{max(done):.4f}", mean=f"{statistics.fmean(done):.4f}")

        try:
            evaluations = self.problem.evaluate(chains, seeds, self.backend, on_progress)
        finally:
            if bar is not None:
                bar.close()
        self.episodes_run += len(chains) * len(seeds)
        self.env_steps += sum(ep.steps for e in evaluations for ep in e.episodes)
        self.last_evaluations = evaluations
        fitness = [e.fitness for e in evaluations]
        top = int(np.argsort(-np.asarray(fitness), kind="stable")[0])
        best_so_far = max([fitness[top], *(r["best"] for r in st.history)])
        st.ga.tell(fitness)
        st.completed = g
        st.best = {
            "chain": chains[top],
            "fitness": fitness[top],
            "generation": g,
            "success_rate": evaluations[top].success_rate,
            "mean_steps": evaluations[top].mean_steps,
            "episode_seeds": seeds,
        }
        row = {
            "generation": g,
            "best": fitness[top],
            "mean": math.fsum(fitness) / len(fitness),
            "median": float(statistics.median(fitness)),
            "worst": min(fitness),
            "best_so_far": best_so_far,
            "seconds": round(time.perf_counter() - start, 3),
        }
        st.history.append(row)
        self._write_generation()
        self.echo(
            f"gen {g:>3}/{cfg.generations}  best {row['best']:.4f}  mean {row['mean']:.4f}  "
            f"median {row['median']:.4f}  worst {row['worst']:.4f}  best-so-far "
            f"{best_so_far:.4f}  best success {evaluations[top].success_rate:.0%}  "
            f"{row['seconds']:.1f} s{self._eta()}"
        )
        return row

    def _eta(self) -> str:
        left = self.config.generations - self.state.completed
        if left <= 0:
            return ""
        per = statistics.fmean(r["seconds"] for r in self.state.history[-5:])
        return f"  (ETA {left * per:.0f} s)"

    def _bar(self, generation: int) -> Any:
        if not self.progress:
            return None
        from tqdm import tqdm

        return tqdm(
            total=self.config.ga.population,
            desc=f"gen {generation}/{self.config.generations}",
            unit="ind",
            file=sys.stderr,
            leave=False,
            dynamic_ncols=True,
        )

    def train(self) -> RunState:
        """Generations until ``config.generations`` are done; returns the state."""
        while self.state.completed < self.config.generations:
            self.run_generation()
        return self.state

    # ------------------------------------------------------------------ outputs

    def best_params(self) -> np.ndarray:
        assert self.state.best is not None
        return replay_chain(self.state.best["chain"], self.config.ga.sigma)

    def best_policy(self) -> Any:
        from policies.neural import NeuralPolicy

        name = "nn" if self.out_dir is None else f"nn:{self.out_dir / 'best.pt'}"
        return NeuralPolicy(self.best_params(), name=name)

    def _write_generation(self) -> None:
        if self.out_dir is None:
            return
        from policies.neural import save_policy

        assert self.state.best is not None
        save_policy(
            self.out_dir / "best.pt",
            self.best_params(),
            best_metadata(self.config, self.state.best),
        )
        write_text_atomic(self.out_dir / "history.csv", history_csv(self.state.history))
        save_checkpoint(self.out_dir / "checkpoint", self.config, self.state)

    def write_all(self) -> None:
        """Rewrite best.pt, history.csv, checkpoint and convergence.png from the state."""
        if self.out_dir is None or self.state.best is None:
            return
        self._write_generation()
        sc = self.config.scenario
        plot_convergence(
            self.out_dir / "convergence.png",
            self.state.history,
            f"{sc.name}, actuation noise {sc.actuation_noise}, seed {self.config.ga.seed}: "
            f"M={self.config.ga.population}, {self.config.episodes_per_eval} episodes/evaluation",
        )

    def heldout(self, count: int | None = None) -> dict[str, Any]:
        """Best policy and Strombom on held-out seeds: success rate, median steps, fitness."""
        from policies import StrombomPolicy
        from shepherd2d.metrics import summarise

        n = self.config.heldout if count is None else count
        seeds = [HELDOUT_BASE + i for i in range(n)]
        sc = self.config.scenario
        policies = {"nn": self.best_policy(), "strombom": StrombomPolicy()}
        pieces = split(seeds, self.backend.chunks_for(len(seeds)) // 2 or 1)
        tasks = [EpisodesTask(sc, pol, tuple(p)) for pol in policies.values() for p in pieces]
        results = self.backend.map(run_episodes_task, tasks)
        out: dict[str, Any] = {"seeds": [seeds[0], seeds[-1]], "episodes": n, "policies": {}}
        for j, name in enumerate(policies):
            metrics = [m for part in results[j * len(pieces) : (j + 1) * len(pieces)] for m in part]
            summary = summarise(metrics)
            summary["mean_fitness"] = math.fsum(
                metrics_fitness(m, sc, self.config.distance) for m in metrics
            ) / len(metrics)
            out["policies"][name] = summary
        self.episodes_run += 2 * n
        return out

    def finish(
        self, *, video: bool = True, warn: Callable[[str], None] | None = None
    ) -> dict[str, Any] | None:
        """Final files, held-out comparison (printed) and the video."""
        warn = warn or (lambda line: print(line, file=sys.stderr, flush=True))
        self.write_all()
        report = None
        if self.config.heldout > 0:
            report = self.heldout()
            first, last = report["seeds"]
            self.echo(
                f"held-out comparison: {report['episodes']} episodes per policy, seeds "
                f"{first}..{last} (never used in training)"
            )
            for name, s in report["policies"].items():
                label = "nn (best.pt)" if name == "nn" else name
                med = s["median_steps_success"]
                self.echo(
                    f"  {label:<13} success {s['success_rate']:>6.1%}  median steps "
                    f"{s['median_steps']:>6.0f}  (successful: "
                    f"{'-' if med is None else f'{med:.0f}'})  mean fitness "
                    f"{s['mean_fitness']:.4f}"
                )
            if self.out_dir is not None:
                write_text_atomic(
                    self.out_dir / "heldout.json", json.dumps(report, indent=1) + "\n"
                )
        if video and self.out_dir is not None:
            self.render_video(warn)
        return report

    def render_video(self, warn: Callable[[str], None]) -> Path | None:
        assert self.out_dir is not None
        try:
            from shepherd2d.render import render_episode
        except ImportError as exc:
            warn(f"warning: video skipped: shepherd2d.render is not available ({exc})")
            return None
        from policies import StrombomPolicy

        out = self.out_dir / VIDEO_NAME
        policy = self.best_policy()
        try:
            # render_episode writes atomically itself
            render_episode(
                self.config.scenario,
                policy,
                HELDOUT_BASE,
                out,
                every=VIDEO_EVERY,
                compare=StrombomPolicy(),
                progress=self.progress,
            )
        except Exception as exc:  # the run's results are saved; a failed video is a warning
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            warn(f"warning: video skipped: {type(exc).__name__}: {first[:200]}")
            return None
        self.echo(f"video: {out} (held-out seed {HELDOUT_BASE}, best policy | strombom)")
        return out
