"""The learner ladder: every selector, one set of held-out seeds, run-level intervals.

A *learner* is a row label and a policy name (anything :func:`policies.get_policy`
reads).  Trained learners name their files with placeholders filled per cell:
``{noise}`` (the level as in file names, ``0.5``), ``{reading}`` (the noise model) and
``{run}`` (0 .. runs - 1), e.g. ``nn:results/ladder/ga/{reading}/noise-{noise}-run-{run}.pt``;
each run is one training run, so the intervals are over runs, as the study's are.  A
heuristic or the oracle is one "run": its intervals are over episodes.  ``bound`` is no
policy: the kinematic lower bound of each start (docs/MODEL.md, "Kinematic bound"),
efficiency 1 by definition.  ``sweep:DIR`` (``DIR`` may hold ``{reading}``) is the
networks a sweep trained (:mod:`evolve.study.sweep`): run r of level x is the network
of ``DIR/jobs/ga/noise-x-run-r.json``; where the sweep already evaluated it on exactly the
cell's scenario and seeds (``DIR/jobs/eval/nn-noise-x-run-r.json``), those episodes are
taken as they are (same network, scenario and seeds give the same episodes), else they
are run.

One cell = (learner, reading, noise, run), a :class:`~evolve.study.jobs.Job` of its own:
the cell's episodes run on the same seeds for every learner (``seed``, ``seed + 1``, ...,
by default the project's held-out seeds, never used in training), each job's result is
filed on disk, and a resumed ladder runs only the cells it lacks.

Statistics of a row (all episodes of all its runs, a failure counted at the budget):

* ``success``: the share of episodes that ended with every sheep in the goal;
* ``median_steps``: the median of the episodes' steps, a failure counted at the budget;
* ``efficiency``: the median of bound_steps / steps (:func:`shepherd2d.metrics.efficiency`);
* each with a 95 % percentile bootstrap interval that resamples whole runs (with one run,
  whole episodes), :data:`N_BOOT` resamples from a fixed seed.
"""

from __future__ import annotations

import json
import math
import string
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from policies import is_oracle
from shepherd2d.fileio import write_files_atomic
from shepherd2d.runner import run_episodes, start_bound_steps
from shepherd2d.scenario import Scenario

from ..core.backends import check_backend, make_backend
from ..core.problem import decode
from .jobs import JOB_FORMAT, Guarded, Job, JobStats, JobStore, run_jobs
from .sweep import csv_text, level_name

BOUND = "bound"
"""The learner that is the kinematic lower bound itself (no policy)."""
N_BOOT = 2000
"""Bootstrap resamples per interval."""
PLACEHOLDERS = ("noise", "reading", "run")
COLUMNS = (
    "learner",
    "reading",
    "noise",
    "runs",
    "episodes",
    "success",
    "success_lo",
    "success_hi",
    "median_steps",
    "median_steps_lo",
    "median_steps_hi",
    "efficiency",
    "efficiency_lo",
    "efficiency_hi",
    "deployable",
)
"""Columns of ``learners.csv``."""


class LadderError(ValueError):
    """A learner or a setting the ladder cannot use; the message is one line."""


@dataclass(frozen=True)
class Learner:
    """One rung of the ladder."""

    name: str
    """Row label (letters, digits, ``-``, ``_``, ``.``)."""
    policy: str
    """Policy name, with ``{noise}``, ``{reading}``, ``{run}`` filled per cell; ``bound``."""
    runs: int = 1
    """Training runs per cell; more than one needs ``{run}`` in ``policy`` (a sweep
    numbers its own runs)."""
    deployable: bool = True
    """False for what reads the simulator's true state (the oracle) and for the bound."""

    def policy_name(self, *, noise: float, reading: str, run: int) -> str:
        """The policy name of one cell."""
        return self.policy.format(noise=level_name(noise), reading=reading, run=run)


def parse_learner(text: str) -> Learner:
    """``NAME=POLICY`` or ``NAME=POLICY@RUNS``; LadderError naming what is wrong."""
    name, eq, policy = text.partition("=")
    if not eq or not name or not policy:
        raise LadderError(f"--learner {text!r}: expected NAME=POLICY[@RUNS]")
    if not all(c.isalnum() or c in "-_." for c in name):
        raise LadderError(f"--learner {text!r}: a name is letters, digits, '-', '_', '.'")
    runs = 1
    if "@" in policy:
        policy, _, count = policy.rpartition("@")
        if not count.isdigit() or not 1 <= int(count) <= 100:
            raise LadderError(f"--learner {text!r}: runs must be a whole number in [1, 100]")
        runs = int(count)
    try:
        fields = {f for _, f, _, _ in string.Formatter().parse(policy) if f}
    except ValueError as exc:
        raise LadderError(f"--learner {text!r}: {exc}") from None
    unknown = sorted(fields - set(PLACEHOLDERS))
    if unknown:
        raise LadderError(
            f"--learner {text!r}: unknown placeholder {{{unknown[0]}}} "
            f"(known: {', '.join('{' + p + '}' for p in PLACEHOLDERS)})"
        )
    if runs > 1 and "run" not in fields and not policy.startswith("sweep:"):
        raise LadderError(f"--learner {text!r}: {runs} runs need {{run}} in the policy name")
    deployable = policy != BOUND and not is_oracle(policy)
    return Learner(name=name, policy=policy, runs=runs, deployable=deployable)


def cell_scenario(base: Scenario, *, noise: float, reading: str) -> Scenario:
    """The base scenario at one actuation noise level under one noise reading."""
    return base.replace(actuation_noise=noise, model=replace(base.model, noise_model=reading))


def cell_jobs(
    learners: Sequence[Learner],
    *,
    base: Scenario,
    noises: Sequence[float],
    readings: Sequence[str],
    seeds: Sequence[int],
) -> list[Job]:
    """One job per (learner, reading, noise, run), in row order."""
    jobs = []
    for learner in learners:
        for reading in readings:
            for noise in noises:
                scenario = cell_scenario(base, noise=noise, reading=reading)
                for run in range(learner.runs):
                    policy = learner.policy_name(noise=noise, reading=reading, run=run)
                    spec = {
                        "learner": learner.name,
                        "policy": policy,
                        "reading": reading,
                        "noise": noise,
                        "run": run,
                        "scenario": scenario.to_dict(),
                        "seeds": [int(seeds[0]), len(seeds)],
                    }
                    jobs.append(
                        Job(
                            kind=learner.name,
                            name=f"{reading}-noise-{level_name(noise)}-run-{run}",
                            spec=spec,
                            payload=scenario,
                        )
                    )
    return jobs


def _read_job(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise LadderError(f"{path}: not a readable sweep job file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != JOB_FORMAT:
        raise LadderError(f"{path}: not a sweep job file")
    return data


def sweep_network(folder: Path, noise: float, run: int) -> Any:
    """The policy a sweep's run trained at level ``noise`` (LadderError naming the file),
    its record checked first: the genome (135 finite weights a network can compute with,
    or a chain of seeds with the sigma it was drawn with).  The policy's ``metadata``
    holds the run's ``noise`` (actuation, perception, reading), as a policy file's does,
    for :func:`claim_problem`."""
    from policies.mlp import MAX_WEIGHT, N_PARAMS

    path = folder / "jobs" / "ga" / f"noise-{level_name(noise)}-run-{run}.json"
    data = _read_job(path)
    try:
        best, spec = data["result"]["best"], data["spec"]
        sc = spec["scenario"]
        noise_record = {
            "actuation": float(sc["actuation_noise"]),
            "perception": float(sc["perception_noise"]),
            "model": str(sc["model"]["noise_model"]),
        }
        if "weights" in best:
            weights = best["weights"]
            if not (
                isinstance(weights, list)
                and len(weights) == N_PARAMS
                and all(
                    isinstance(w, (int, float))
                    and not isinstance(w, bool)
                    and math.isfinite(w)
                    and abs(w) <= MAX_WEIGHT
                    for w in weights
                )
            ):
                raise ValueError("best.weights")
            policy = decode(weights, 0.0, encoding="weights")
        else:
            chain, sigma = best["chain"], spec["sigma"]
            if not (
                isinstance(chain, list)
                and chain
                and all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c < 2**32
                        for c in chain)
            ):  # fmt: skip
                raise ValueError("best.chain")
            if not (isinstance(sigma, (int, float)) and math.isfinite(sigma) and 0 < sigma <= 10):
                raise ValueError("spec.sigma")
            policy = decode(chain, sigma)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise LadderError(f"{path}: no network in it (bad field {exc})") from None
    policy.metadata = {"noise": noise_record, "sweep_job": str(path)}
    return policy


def claim_problem(
    policy: Any, template: str, *, noise: float, scenario: Scenario, reading: str
) -> str | None:
    """Why the network a rung names is not what the rung claims it is, or None.  A rung
    whose name fills ``{noise}`` claims a network trained at that *actuation* noise level
    (at the cell's perception noise); one that fills ``{reading}`` claims that reading.
    Checked against what the policy records of its training (a policy file's ``noise``, an
    actor's ``noise`` and ``config``, a sweep run's scenario): a perception sweep's
    network named by ``{noise}`` is refused, as is a displacement-trained one named by
    ``{reading}`` for heading."""
    meta = getattr(policy, "metadata", None)
    if not isinstance(meta, dict) or not isinstance(meta.get("noise"), dict):
        return None
    trained = meta["noise"]
    fields = {f for _, f, _, _ in string.Formatter().parse(template) if f}
    where = meta.get("sweep_job", getattr(policy, "name", template))
    if "noise" in fields or template.startswith("sweep:"):
        actuation, perception = trained.get("actuation"), trained.get("perception")
        if perception != scenario.perception_noise or actuation != noise:
            kind = (
                "a perception-noise network"
                if perception not in (None, scenario.perception_noise)
                else "a network of another actuation noise"
            )
            return (
                f"{where}: {kind} (trained at actuation noise {actuation}, perception noise "
                f"{perception}), not the actuation noise {level_name(noise)} (perception "
                f"{scenario.perception_noise}) the rung names"
            )
    if "reading" in fields:
        config = meta.get("config") if isinstance(meta.get("config"), dict) else {}
        model = trained.get("model", config.get("noise_model"))
        if model is not None and model != reading:
            return f"{where}: trained under the {model} reading, not the {reading} the rung names"
    return None


def _sweep_episodes(
    folder: Path, noise: float, run: int, scenario: Scenario, seeds: list[int]
) -> dict[str, Any] | None:
    """The sweep's own evaluation of the run, if it ran exactly this cell."""
    path = folder / "jobs" / "eval" / f"nn-noise-{level_name(noise)}-run-{run}.json"
    if not path.is_file():
        return None
    data = _read_job(path)
    spec = data.get("spec", {})
    if spec.get("scenario") != scenario.to_dict() or spec.get("seeds") != [seeds[0], len(seeds)]:
        return None
    episodes = data["result"]["episodes"]
    if any("bound_steps" not in e for e in episodes):
        return None  # an old sweep: run the episodes again
    return {
        "success": [int(e["success"]) for e in episodes],
        "steps": [int(e["steps"]) for e in episodes],
        "bound_steps": [int(e["bound_steps"]) for e in episodes],
    }


def cell_policy(
    name: str,
    noise: float,
    run: int,
    *,
    template: str | None = None,
    scenario: Scenario | None = None,
    reading: str | None = None,
) -> Any:
    """The policy a filled rung name stands for: a sweep's run (:func:`sweep_network`) or
    any name :func:`policies.get_policy` knows (LadderError or PolicyError naming it); with
    the rung's ``template``, the cell's ``scenario`` and ``reading``, also checked to be
    what the rung claims (:func:`claim_problem`)."""
    from policies import get_policy  # the ladder's workers load the policy themselves

    if name.startswith("sweep:"):
        policy = sweep_network(Path(name.removeprefix("sweep:")), noise, run)
    else:
        policy = get_policy(name)
    if template is not None and scenario is not None and reading is not None:
        problem = claim_problem(policy, template, noise=noise, scenario=scenario, reading=reading)
        if problem is not None:
            raise LadderError(problem)
    return policy


def execute_cell(job: Job) -> dict[str, Any]:
    """Run one cell's episodes: per episode success, steps and bound (lists)."""

    scenario: Scenario = job.payload
    first, count = job.spec["seeds"]
    seeds = list(range(first, first + count))
    name = job.spec["policy"]
    if name == BOUND:
        bounds = start_bound_steps(scenario, seeds)
        return {"success": [1] * count, "steps": bounds, "bound_steps": bounds}
    noise, run = job.spec["noise"], job.spec["run"]
    if name.startswith("sweep:"):
        stored = _sweep_episodes(Path(name.removeprefix("sweep:")), noise, run, scenario, seeds)
        if stored is not None:
            return stored
    metrics, _ = run_episodes(scenario, cell_policy(name, noise, run), seeds)
    return {
        "success": [int(m.success) for m in metrics],
        "steps": [int(m.steps) for m in metrics],
        "bound_steps": [int(m.bound_steps or 0) for m in metrics],
    }


def _bootstrap(
    clusters: list[np.ndarray], statistic: Callable[[np.ndarray], float], seed: int
) -> tuple[float, float]:
    """95 % percentile interval of ``statistic`` over resampled whole clusters."""
    if len(clusters) == 1:  # one run: its episodes are the clusters
        clusters = [np.array([v]) for v in clusters[0]]
    rng = np.random.Generator(np.random.PCG64(seed))
    picks = rng.integers(0, len(clusters), size=(N_BOOT, len(clusters)))
    values = [statistic(np.concatenate([clusters[i] for i in row])) for row in picks]
    lo, hi = np.quantile(values, [0.025, 0.975])
    return float(lo), float(hi)


def ladder_row(
    learner: Learner,
    *,
    reading: str,
    noise: float,
    results: Sequence[dict[str, Any]],
    max_steps: int,
) -> dict[str, Any]:
    """One row of ``learners.csv`` from its runs' cell results."""
    success = [np.asarray(r["success"], dtype=np.float64) for r in results]
    steps = [
        np.where(np.asarray(r["success"]) == 1, np.asarray(r["steps"]), max_steps).astype(
            np.float64
        )
        for r in results
    ]
    eff = []
    for r in results:
        eff.append(
            np.array(
                [
                    float(b) / max(1, s if ok else max_steps)
                    for ok, s, b in zip(r["success"], r["steps"], r["bound_steps"], strict=True)
                ]
            )
        )
    row: dict[str, Any] = {
        "learner": learner.name,
        "reading": reading,
        "noise": noise,
        "runs": len(results),
        "episodes": int(sum(len(s) for s in success)),
        "deployable": int(learner.deployable),
    }
    for seed, (key, clusters, stat) in enumerate(
        (
            ("success", success, np.mean),
            ("median_steps", steps, np.median),
            ("efficiency", eff, np.median),
        )
    ):
        pooled = np.concatenate(clusters)
        row[key] = float(stat(pooled))
        row[f"{key}_lo"], row[f"{key}_hi"] = _bootstrap(clusters, stat, seed)
    return row


__all__ = [
    "BOUND",
    "COLUMNS",
    "LadderError",
    "LadderOutcome",
    "Learner",
    "cell_jobs",
    "cell_policy",
    "cell_scenario",
    "claim_problem",
    "execute_cell",
    "ladder_figure",
    "ladder_row",
    "parse_learner",
    "run_ladder",
    "sweep_network",
]


@dataclass(frozen=True)
class LadderOutcome:
    """What :func:`run_ladder` wrote and ran."""

    rows: list[dict[str, Any]]
    ran: int
    skipped: int


def run_ladder(
    learners: Sequence[Learner],
    *,
    base: Scenario,
    noises: Sequence[float],
    readings: Sequence[str],
    seeds: Sequence[int],
    out: Path,
    command: str,
    workers: int | None = None,
    ray: str | None = None,
    resume: bool = False,
    figure: bool = True,
    log: Callable[[str], None] | None = None,
) -> LadderOutcome:
    """Every cell (resuming filed ones with ``resume``), then ``learners.csv``,
    ``learners.json`` (settings and the command) and ``learners.png`` in ``out``."""
    log = log or (lambda line: print(line, flush=True))
    check_backend(workers, ray)
    jobs = cell_jobs(learners, base=base, noises=noises, readings=readings, seeds=seeds)
    store = JobStore(out / "jobs")
    stats = JobStats()
    backend = make_backend(workers, ray)
    log(
        f"ladder: {len(learners)} learners x {len(readings)} readings x {len(noises)} levels, "
        f"{len(jobs)} cells of {len(seeds)} episodes (seeds {seeds[0]}..{seeds[-1]}); "
        f"{backend.describe()}; out {out}"
    )
    with backend:
        results = run_jobs(
            jobs, backend, store, resume=resume, stats=stats, log=log, fn=Guarded(execute_cell)
        )
    if stats.failed:
        raise LadderError(f"ladder: {len(stats.failed)} cell(s) failed: {stats.failed[0]}")
    rows = []
    for learner in learners:
        for reading in readings:
            for noise in noises:
                cell = [
                    results[j.key]
                    for j in jobs
                    if j.kind == learner.name
                    and j.spec["reading"] == reading
                    and j.spec["noise"] == noise
                ]
                rows.append(
                    ladder_row(
                        learner,
                        reading=reading,
                        noise=noise,
                        results=cell,
                        max_steps=base.max_steps,
                    )
                )
    settings = {
        "command": command,
        "scenario": base.to_dict(),
        "noises": list(noises),
        "readings": list(readings),
        "seeds": [int(seeds[0]), len(seeds)],
        "learners": [
            {"name": x.name, "policy": x.policy, "runs": x.runs, "deployable": x.deployable}
            for x in learners
        ],
    }
    files: dict[Path, str | bytes] = {
        out / "learners.json": json.dumps(settings, indent=1, allow_nan=False) + "\n",
        out / "learners.csv": csv_text(rows, COLUMNS),
    }
    if figure:
        files[out / "learners.png"] = ladder_figure(rows)
    write_files_atomic(files)
    return LadderOutcome(rows=rows, ran=len(stats.run), skipped=len(stats.skipped))


def ladder_figure(rows: Sequence[dict[str, Any]]) -> bytes:
    """Efficiency against noise, one panel per reading, one line per learner (PNG)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    readings = list(dict.fromkeys(r["reading"] for r in rows))
    learners = list(dict.fromkeys(r["learner"] for r in rows))
    fig, axes = plt.subplots(1, len(readings), figsize=(5 * len(readings), 4), squeeze=False)
    for ax, reading in zip(axes[0], readings, strict=True):
        for name in learners:
            pts = [r for r in rows if r["learner"] == name and r["reading"] == reading]
            x = [r["noise"] for r in pts]
            y = [r["efficiency"] for r in pts]
            err = [
                [r["efficiency"] - r["efficiency_lo"] for r in pts],
                [r["efficiency_hi"] - r["efficiency"] for r in pts],
            ]
            style = "-o" if pts and pts[0]["deployable"] else "--s"
            ax.errorbar(x, y, yerr=err, fmt=style, capsize=3, label=name)
        ax.set_title(f"{reading} reading")
        ax.set_xlabel("actuation noise")
        ax.set_ylabel("efficiency (bound / steps, median)")
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()
