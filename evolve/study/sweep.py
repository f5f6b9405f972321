"""The sweep: the paper's experiments (Section V, Figures 1-5) in one call.

For every noise level, R independent GA runs (Algorithm 1 with the paper's settings), then
the best policy of every run, Strombom and CAD-SHEEP on the same held-out episodes.

Jobs.  A *GA job* is one (level, run): a whole evolution, in-process (one batched world
per generation), seeded by ``run_seed(base, level, run)``.  An *evaluation job* is one
(policy, level[, run]): ``eval_episodes`` episodes on the held-out seeds
``10**9 .. 10**9 + K - 1`` (training seeds are below 10**9, see :mod:`evolve.core.problem`),
the same for every policy and level.  Jobs run through :mod:`evolve.study.jobs` on a local
process pool or Ray: they are pure functions of their spec, each finished one is filed in
``DIR/jobs/<kind>/<name>.json`` (a resumed sweep skips it), and a job that fails twice
stops the sweep (:class:`SweepFailed`) naming it.  The command line is
:mod:`evolve.cli.sweep` (``python -m evolve.sweep``).

Outputs in DIR: ``results.csv`` (one row per evaluation episode), ``summary.csv`` (per
policy and level; the R networks pooled as ``nn``), ``runs.csv`` (per GA run),
``convergence.csv`` (per level, run and generation), ``claims.json`` (the paper's claims
tested), ``sweep.json`` (settings, seeds, wall time), ``best/noise-X.pt`` (the best
network per level) and the figures ``fig1_convergence.png`` .. ``fig5_steps_vs_cadsheep.png``.

``sweep.json`` describes the study, not the last call: every invocation (first run and
each ``--resume``) is appended to ``invocations`` with its wall time, jobs run and
skipped, command, git commit (``None`` outside a git checkout) and start and finish
times; the top-level ``wall_seconds`` is the study's wall time, the *sum* over the
invocations that ran jobs (a resume that only re-writes the tables or installs the
policies adds nothing; the time between invocations is not counted), and the top-level
``command`` and ``commit`` are those of the first invocation that ran jobs
(:func:`study_record`).  ``jobs_run``, ``jobs_skipped`` and ``jobs_retried`` stay this
call's.  In a recorded command every path is relative to the output folder (``--out .``;
:func:`recorded_command`), so the record stays true when the folder is moved as a whole.

The folder.  :func:`inspect_folder` tells whether a folder holds a sweep and whether it
is the sweep of given settings (every finished job file in it is one of this sweep's
jobs with the same spec; without job files, ``sweep.json`` records the same settings);
:func:`remove_sweep_files` deletes what a sweep writes (the job files, the CSVs,
``claims.json``, ``sweep.json``, the figures and ``best/*noise-*.pt``) and nothing else.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import re
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from policies.policy_file import save_policy
from shepherd2d.fileio import OutputError, format_problem, write_bytes_atomic, write_text_atomic
from shepherd2d.params import ModelParams
from shepherd2d.runner import run_episodes, start_bound_steps

from ..core.backends import InProcess, check_backend, make_backend
from ..core.config import RunConfig, SweepConfig, run_seed
from ..core.problem import HELDOUT_BASE, decode, entry_weights, heldout_seeds, metrics_fitness
from ..core.run import Evolution
from ..watch.checkpoint import best_metadata, first_difference, lookup_path
from .figures import FIGURES
from .jobs import JOB_FORMAT, Guarded, Job, JobStats, JobStore, run_jobs

RESULT_COLUMNS = (
    "policy",
    "sweep",
    "noise",
    "actuation",
    "perception",
    "run",
    "seed",
    "success",
    "steps",
    "final_gcm_goal",
    "final_route_goal",
    "mean_sheep_goal",
    "mean_gcm_goal",
    "drive",
    "collect",
    "rest",
    "switches",
    "dog_path",
    "stalled_steps",
)
ADDED_RESULT_COLUMNS = ("bound_steps",)
"""Columns of ``results.csv`` added after sweeps were first stored, after ``fitness`` (the
last of the first ones) so that readers by position keep working: the episode's kinematic
bound (issue 20).  An evaluation job filed before it existed has no ``bound_steps`` in its
episodes; a resumed sweep fills it in from the episode's start (:func:`start_bound_steps`:
the bound depends only on the scenario and the seed), so every row of one ``results.csv``
has every column."""


def level_name(level: float) -> str:
    """A level as it appears in file and job names (``0.6``, ``0.0``, ``0.25``)."""
    return f"{level:.2f}".rstrip("0").rstrip(".") if level != int(level) else f"{level:.1f}"


def _ga_job(cfg: SweepConfig, level: float, run: int) -> Job:
    rc = cfg.run_config(level, run)
    spec = {"kind": "ga", "level": level, "run": run, **rc.identity()}
    spec["generations"] = rc.generations
    return Job("ga", f"noise-{level_name(level)}-run-{run}", spec, rc)


def _eval_job(
    cfg: SweepConfig, policy: str, level: float, run: int | None, best: dict[str, Any] | None
) -> Job:
    """An evaluation job: a baseline (``best`` None) or a run's chosen network (``best``,
    the run's record: a GA's ``chain`` with the sweep's sigma, or CMA-ES's ``weights``)."""
    sc = cfg.scenario_at(level)
    seeds = heldout_seeds(cfg.eval_episodes)
    spec: dict[str, Any] = {
        "kind": "eval",
        "policy": policy,
        "level": level,
        "run": run,
        "scenario": sc.to_dict(),
        "seeds": [seeds[0], len(seeds)],
        "distance": cfg.distance,
    }
    if best is not None and "weights" in best:  # CMA-ES: the weights themselves
        spec["weights"] = best["weights"]
    elif best is not None:
        spec["chain"] = best["chain"]
        spec["sigma"] = cfg.ga.sigma
    name = f"{policy}-noise-{level_name(level)}" + ("" if run is None else f"-run-{run}")
    return Job("eval", name, spec, (sc, seeds))


def execute_job(job: Job) -> dict[str, Any]:
    """Run one job (module level, picklable); returns its JSON-ready result."""
    if job.kind == "ga":
        rc: RunConfig = job.payload
        start = time.perf_counter()
        evo = Evolution(rc, _OneChunk())
        evo.train()
        return {
            "history": evo.state.history,
            "best": evo.state.best,
            "episodes": evo.episodes_run,
            "env_steps": evo.env_steps,
            "seconds": round(time.perf_counter() - start, 3),
        }
    if job.kind == "eval":
        from policies import get_policy

        scenario, seeds = job.payload
        if "weights" in job.spec:
            policy = decode(job.spec["weights"], 0.0, encoding="weights")
        elif "chain" in job.spec:
            policy = decode(job.spec["chain"], job.spec["sigma"])
        else:
            policy = get_policy(job.spec["policy"])
        start = time.perf_counter()
        metrics, _ = run_episodes(scenario, policy, seeds)
        episodes = []
        for m in metrics:
            d = m.to_dict()
            d["fitness"] = metrics_fitness(m, scenario, job.spec["distance"])
            episodes.append(d)
        return {"episodes": episodes, "seconds": round(time.perf_counter() - start, 3)}
    raise ValueError(f"unknown job kind {job.kind!r}")


class _OneChunk(InProcess):
    """In-process, the whole generation in one batched world (M x E episodes together).

    Faster than cutting it into pieces (one step of Python work per batch) and gives the
    same fitness values: an episode's result does not depend on its batch."""

    def chunks_for(self, n: int) -> int:
        return 1


@dataclass
class SweepOutcome:
    """Everything a finished sweep computed (what its files hold)."""

    config: SweepConfig
    stats: JobStats
    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    convergence: list[dict[str, Any]]
    claims: dict[str, Any]
    seconds: float
    out: Path


def run_sweep(
    cfg: SweepConfig,
    out: Path,
    *,
    workers: int | None = None,
    ray: str | None = None,
    resume: bool = False,
    log: Callable[[str], None] | None = None,
    install: Path | None = None,
    figures: bool = True,
) -> SweepOutcome:
    """Every job of the sweep (resuming finished ones with ``resume``), then its tables,
    claims, best networks (copied to ``install`` if given) and figures in ``out``."""
    from . import figures as figs
    from .summary import claims as make_claims
    from .summary import convergence_rows, summarise_rows

    log = log or (lambda line: print(line, flush=True))
    check_backend(workers, ray)  # a bad count or address: nothing created
    start = time.perf_counter()
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    out.mkdir(parents=True, exist_ok=True)
    store = JobStore(out / "jobs", upgrade=upgraded_spec)
    stats = JobStats()
    ga_jobs = [_ga_job(cfg, lv, r) for lv in cfg.levels for r in range(cfg.runs)]
    base_jobs = [_eval_job(cfg, p, lv, None, None) for lv in cfg.levels for p in cfg.policies]
    backend = make_backend(workers, ray)
    work = Guarded(execute_job)
    log(
        f"sweep: {cfg.scenario.name}, {cfg.sweep} noise levels {list(cfg.levels)}, "
        f"{cfg.runs} runs each; "
        + ("" if cfg.algorithm == "ga" else "CMA-ES (pycma), ")
        + f"M={cfg.ga.population}, G={cfg.generations}, "
        f"T={cfg.ga.parents}, elite {cfg.ga.elite}, "
        f"sigma={cfg.ga.sigma:.4g}, {cfg.episodes_per_eval} episodes/eval; held-out "
        f"{cfg.eval_episodes} episodes (seeds {HELDOUT_BASE}.."
        f"{HELDOUT_BASE + cfg.eval_episodes - 1}); "
        f"{backend.describe()}; out {out}"
    )
    with backend:
        log(f"phase 1: {len(ga_jobs)} GA jobs and {len(base_jobs)} baseline evaluations")
        res = run_jobs(
            ga_jobs + base_jobs, backend, store, resume=resume, stats=stats, log=log, fn=work
        )
        nn_jobs = []
        if not stats.failed:
            for job in ga_jobs:
                best = res[job.key]["best"]
                nn_jobs.append(_eval_job(cfg, "nn", job.spec["level"], job.spec["run"], best))
            log(f"phase 2: {len(nn_jobs)} evaluations of the evolved networks")
            res.update(
                run_jobs(nn_jobs, backend, store, resume=resume, stats=stats, log=log, fn=work)
            )
    if stats.failed:
        raise SweepFailed(stats.failed)

    rows = result_rows(cfg, base_jobs + nn_jobs, res)
    histories = {(job.spec["level"], job.spec["run"]): res[job.key]["history"] for job in ga_jobs}
    conv = convergence_rows(histories)
    summary = summarise_rows(rows)
    claims = make_claims(rows, conv)
    _write_csv(out / "results.csv", rows, [*RESULT_COLUMNS, "fitness", *ADDED_RESULT_COLUMNS])
    _write_csv(out / "summary.csv", summary, list(summary[0].keys()))
    _write_csv(out / "convergence.csv", conv, list(conv[0].keys()))
    write_text_atomic(out / "claims.json", json.dumps(claims, indent=1, allow_nan=False) + "\n")
    runs = run_rows(cfg, ga_jobs, res, rows)
    _write_csv(out / "runs.csv", runs, list(RUN_COLUMNS))
    for r in runs:
        if r["flagged"]:
            log(
                f"warning: noise {level_name(r['noise'])} run {r['run']}: the chosen network "
                f"never succeeds on the {cfg.validation_episodes} validation episodes"
            )
    best = _write_best(cfg, out, ga_jobs, res, runs)
    if install is not None:
        install.mkdir(parents=True, exist_ok=True)
        for path in best.values():
            write_bytes_atomic(install / path.name, path.read_bytes())
        log(f"installed {len(best)} policies in {install}/")
    if figures:
        figs.all_figures(out, rows, summary, conv, cfg)
    seconds = time.perf_counter() - start
    invocation = {
        "wall_seconds": round(seconds, 1),
        "jobs_run": len(stats.run),
        "jobs_skipped": len(stats.skipped),
        "command": recorded_command(sys.argv[1:], out),
        "commit": git_commit(),
        "started": started,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    meta = {
        "config": sweep_settings(cfg),
        "run_seeds": {
            level_name(lv): [run_seed(cfg.ga.seed, lv, r) for r in range(cfg.runs)]
            for lv in cfg.levels
        },
        "heldout_seeds": [HELDOUT_BASE, HELDOUT_BASE + cfg.eval_episodes - 1],
        "jobs_run": len(stats.run),
        "jobs_skipped": len(stats.skipped),
        "jobs_retried": stats.retried,
        **study_record([*_previous_invocations(out / "sweep.json"), invocation]),
    }
    write_text_atomic(out / "sweep.json", json.dumps(meta, indent=1, allow_nan=False) + "\n")
    log(
        f"sweep done in {seconds:.0f} s: {len(stats.run)} jobs run, {len(stats.skipped)} "
        f"skipped (already done), {len(stats.retried)} retried; wrote {out}/"
    )
    return SweepOutcome(cfg, stats, rows, summary, conv, claims, seconds, out)


def result_rows(
    cfg: SweepConfig, eval_jobs: Sequence[Job], res: dict[str, Any]
) -> list[dict[str, Any]]:
    """The rows of ``results.csv``: one per episode of each evaluation job, in job order.
    An episode filed without ``bound_steps`` (by a sweep older than the column) gets it
    from its start, once per scenario and seeds (:data:`ADDED_RESULT_COLUMNS`)."""
    rows: list[dict[str, Any]] = []
    starts: dict[str, list[int]] = {}
    for job in eval_jobs:
        sc, seeds = job.payload
        episodes = res[job.key]["episodes"]
        bounds: dict[int, int] = {}
        if any("bound_steps" not in ep for ep in episodes):
            key = json.dumps([sc.to_dict(), list(seeds)], sort_keys=True, allow_nan=False)
            if key not in starts:
                starts[key] = start_bound_steps(sc, seeds)
            bounds = dict(zip(seeds, starts[key], strict=True))
        for ep in episodes:
            row = {
                "policy": job.spec["policy"],
                "sweep": cfg.sweep,
                "noise": job.spec["level"],
                "actuation": sc.actuation_noise,
                "perception": sc.perception_noise,
                "run": "" if job.spec["run"] is None else job.spec["run"],
            }
            row.update({c: ep[c] for c in RESULT_COLUMNS if c in ep})
            row["fitness"] = ep["fitness"]
            row["bound_steps"] = ep["bound_steps"] if "bound_steps" in ep else bounds[ep["seed"]]
            rows.append(row)
    return rows


def sweep_settings(cfg: SweepConfig) -> dict[str, Any]:
    """The settings ``sweep.json`` records (its ``config``)."""
    return {
        "scenario": cfg.scenario.name,
        # only when not the GA: a GA sweep's record and folder hash stay as they were
        **({} if cfg.algorithm == "ga" else {"algorithm": cfg.algorithm}),
        "sweep": cfg.sweep,
        "levels": list(cfg.levels),
        "runs": cfg.runs,
        "population": cfg.ga.population,
        "generations": cfg.generations,
        "truncation": cfg.ga.truncation,
        "elite": cfg.ga.elite,
        "sigma": cfg.ga.sigma,
        "episodes_per_eval": cfg.episodes_per_eval,
        **cfg.protocol(),
        **cfg.variant(),
        "distance": cfg.distance,
        "eval_episodes": cfg.eval_episodes,
        "base_seed": cfg.ga.seed,
        "max_steps": cfg.scenario.max_steps,
        "fixed_actuation": cfg.scenario.actuation_noise,
        "fixed_perception": cfg.scenario.perception_noise,
    }


def sweep_digest(cfg: SweepConfig) -> str:
    """Ten hex digits of a hash of everything that decides the sweep's results (its
    settings, whole scenario and baseline policies)."""
    identity = {
        "settings": sweep_settings(cfg),
        "scenario": cfg.scenario.to_dict(),
        "policies": list(cfg.policies),
    }
    text = json.dumps(identity, sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def default_sweep_folder(cfg: SweepConfig) -> Path:
    """``runs/sweep-[SCENARIO-]KIND-HASH`` (``runs/`` is never a tracked folder of the
    project, so a sweep without ``--out`` cannot replace the shipped ``results/``)."""
    name = cfg.scenario.name
    prefix = "" if name == "debie2021" else f"{Path(name).stem}-"
    return Path("runs") / f"sweep-{prefix}{cfg.sweep}-{sweep_digest(cfg)}"


RUN_COLUMNS = (
    "noise",
    "run",
    "seed",
    "chosen_generation",
    "train_fitness",
    "train_success",
    "train_episodes",
    "validation_fitness",
    "validation_success",
    "heldout_fitness",
    "heldout_success",
    "flagged",
    "heldout_efficiency",
    "start_network",
    "below_best",
)
"""``runs.csv``: one row per GA run -- its returned network's training, validation and
held-out figures kept apart (docs/MODEL.md, "Selection protocol").  The last columns,
added for issue 20: the held-out herding efficiency (median of bound_steps / steps);
whether the run returned its seeded start's network unchanged (``--start strombom``);
whether its held-out success lies below :data:`BELOW_BEST` times the best run's of its
level."""
BELOW_BEST = 0.8
"""A run is *below best* when its held-out success is under this fraction of the best
run's at the same level (the study's robustness target)."""


def run_rows(
    cfg: SweepConfig, ga_jobs: list[Job], res: dict[str, Any], rows: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """The rows of ``runs.csv`` (validation columns empty when the sweep validates nothing)."""
    from .summary import rows_efficiency

    out = []
    for job in ga_jobs:
        level, run = job.spec["level"], job.spec["run"]
        best = res[job.key]["best"]
        mine = [r for r in rows if r["policy"] == "nn" and r["noise"] == level and r["run"] == run]
        out.append(
            {
                "noise": level,
                "run": run,
                "seed": run_seed(cfg.ga.seed, level, run),
                "chosen_generation": best["generation"],
                "train_fitness": best["fitness"],
                "train_success": best["success_rate"],
                "train_episodes": len(best["episode_seeds"]),
                "validation_fitness": best.get("validation_fitness"),
                "validation_success": best.get("validation_success_rate"),
                "heldout_fitness": math.fsum(r["fitness"] for r in mine) / len(mine),
                "heldout_success": sum(bool(r["success"]) for r in mine) / len(mine),
                "flagged": bool(best.get("flagged", False)),
                "heldout_efficiency": rows_efficiency(mine),
                "start_network": "start" in best,
            }
        )
    for row in out:
        best_success = max(r["heldout_success"] for r in out if r["noise"] == row["noise"])
        row["below_best"] = row["heldout_success"] < BELOW_BEST * best_success
    return out


SWEEP_FILES = (
    "results.csv",
    "runs.csv",
    "summary.csv",
    "convergence.csv",
    "claims.json",
    "sweep.json",
    *FIGURES,
)
"""The files a sweep writes at the top of its folder (besides ``jobs/`` and ``best/``)."""
JOB_KINDS = ("ga", "eval")
"""The sub-folders of ``jobs/``."""
_BEST_FILE = re.compile(r"^(perception-)?noise-\d+(\.\d+)?\.pt$")


@dataclass(frozen=True)
class FolderState:
    """What :func:`inspect_folder` found in an output folder."""

    empty: bool
    """No file at all (or no folder)."""
    sweep: bool
    """It holds a sweep: ``sweep.json`` or finished job files."""
    other: str | None
    """Why the sweep it holds is not the sweep of the given settings (None: it is, or
    there is none)."""
    foreign: tuple[str, ...]
    """Top-level entries a sweep does not write."""


def _expected_specs(cfg: SweepConfig) -> dict[str, dict[str, Any]]:
    """The spec of every job of the sweep by key (the evolved networks' evaluations
    without their ``chain`` or ``weights``, which only their GA job decides; a GA's keep
    the sigma its chain is decoded with, a CMA-ES one needs none)."""
    ga_jobs = [_ga_job(cfg, lv, r) for lv in cfg.levels for r in range(cfg.runs)]
    jobs = ga_jobs + [_eval_job(cfg, p, lv, None, None) for lv in cfg.levels for p in cfg.policies]
    specs = {job.key: job.spec for job in jobs}
    for job in ga_jobs:
        nn = _eval_job(cfg, "nn", job.spec["level"], job.spec["run"], None)
        specs[nn.key] = nn.spec if cfg.algorithm == "cmaes" else {**nn.spec, "sigma": cfg.ga.sigma}
    return json.loads(json.dumps(specs, allow_nan=False))


NEW_MODEL_FIELDS = ("calibrated_gain",)
"""Model parameters added after sweeps were first stored; each matters only under a
reading (``noise_model``) that did not exist before it."""
LEGACY_PROTOCOL = {"racing_stages": 1, "validation_episodes": 0, "validation_candidates": 3}
"""What a sweep or GA job recorded before the selection protocol existed used: the paper's
selection (every individual on all E episodes, the last generation's fittest)."""


MODEL_DEFAULTS = {
    f.name: f.default for f in dataclasses.fields(ModelParams) if f.name in NEW_MODEL_FIELDS
}


def upgraded_spec(spec: dict[str, Any]) -> dict[str, Any]:
    """A stored job spec in today's form: a scenario recorded before a model parameter of
    :data:`NEW_MODEL_FIELDS` existed gets that parameter's default, under which it gives the
    results it gave (each is read only by a reading the old spec cannot name)."""
    scenario = spec.get("scenario")
    if isinstance(scenario, dict) and isinstance(scenario.get("model"), dict):
        model = {**MODEL_DEFAULTS, **scenario["model"]}
        return {**spec, "scenario": {**scenario, "model": model}}
    return spec


def _difference(where: Path, stored: Any, expected: Any) -> str | None:
    if isinstance(stored, dict):
        stored = upgraded_spec(stored)
    if isinstance(stored, dict) and "episodes_per_eval" in stored:
        stored = {**LEGACY_PROTOCOL, **stored}
    diff = first_difference(stored, expected)
    if diff is None:
        return None
    return (
        f"{where} was made with {diff}={lookup_path(stored, diff)!r}, this command "
        f"gives {lookup_path(expected, diff)!r}"
    )


def job_files(out: Path) -> list[Path]:
    """The finished-job files in ``out/jobs``."""
    return sorted(p for kind in JOB_KINDS for p in (out / "jobs" / kind).glob("*.json"))


def inspect_folder(cfg: SweepConfig, out: Path) -> FolderState:
    """Whether ``out`` holds a sweep, and whether it is the sweep of ``cfg``; reads only.

    The sweep is that of ``cfg`` when every finished job file in it is one of ``cfg``'s
    jobs, made from the same spec (so a sweep may be resumed with more levels or runs), or,
    with no job files, when its ``sweep.json`` records ``cfg``'s settings.  Damaged job
    files are ignored (a resumed sweep reruns them).  :class:`OutputError` if ``out`` is
    not a folder.
    """
    if not out.exists():
        return FolderState(empty=True, sweep=False, other=None, foreign=())
    if not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a folder")
    try:
        entries = sorted(p.name for p in out.iterdir())
        empty = next((p for p in out.rglob("*") if not p.is_dir()), None) is None
        files = job_files(out)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot read it ({exc.strerror or exc})") from None
    foreign = tuple(n for n in entries if n not in (*SWEEP_FILES, "jobs", "best"))
    meta = out / "sweep.json"
    sweep = bool(files) or meta.is_file()
    other: str | None = None
    if files:
        expected = _expected_specs(cfg)
        for path in files:
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if format_problem(data, marker=JOB_FORMAT, version=None, what="job file"):
                continue
            key = f"{path.parent.name}/{path.stem}"
            spec = data.get("spec")
            if key not in expected:
                other = f"{path} is a job this command does not have (other levels or runs)"
                break
            if isinstance(spec, dict) and key.startswith("eval/nn-"):
                spec = {k: v for k, v in spec.items() if k not in ("chain", "weights")}
            other = _difference(path, spec, expected[key])
            if other is not None:
                break
    elif sweep:
        try:
            stored = json.loads(meta.read_text()).get("config")
        except (OSError, ValueError, AttributeError):
            stored = None
        if stored is None:
            other = f"{meta} is unreadable or records no settings"
        else:
            other = _difference(
                meta, stored, json.loads(json.dumps(sweep_settings(cfg), allow_nan=False))
            )
    return FolderState(empty=empty, sweep=sweep, other=other, foreign=foreign)


def _rmdir_if_empty(folder: Path) -> None:
    if folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()


def remove_sweep_files(out: Path) -> list[Path]:
    """Delete what a sweep writes in ``out`` -- the job files, :data:`SWEEP_FILES` and
    ``best/*noise-*.pt`` (and those folders once empty) -- and nothing else; returns the
    files deleted."""
    removed: list[Path] = [p for p in job_files(out) if p.is_file()]
    removed += [out / name for name in SWEEP_FILES if (out / name).is_file()]
    best = out / "best"
    if best.is_dir():
        removed += sorted(p for p in best.iterdir() if _BEST_FILE.match(p.name) and p.is_file())
    for path in removed:
        path.unlink()
    for folder in (*(out / "jobs" / kind for kind in JOB_KINDS), out / "jobs", best):
        _rmdir_if_empty(folder)
    return removed


PATH_OPTIONS = ("--out", "--install-policies", "--scenario")
"""Options of ``python -m evolve.sweep`` whose value may be a path (``--scenario`` only when
it names a file: a path with a folder in it or a ``.toml`` name, not a shipped map)."""


def recorded_command(argv: Sequence[str], out: Path) -> str:
    """The command ``argv`` with the value of every option of :data:`PATH_OPTIONS` made
    relative to the output folder ``out`` (``--out`` itself becomes ``.``, a sensitivity
    study's ``--out`` ``..`` in each of its sweeps), so that a folder moved as a whole, or
    made under another checkout's absolute path, still records a command that is true of
    it: a path in it is read from the folder that holds the record."""
    folder = out.resolve()

    def relative(flag: str, value: str) -> str:
        if flag == "--scenario" and "/" not in value and not value.endswith(".toml"):
            return value  # a shipped scenario's name
        try:
            return os.path.relpath(Path(value).resolve(), folder)
        except ValueError:  # another drive (Windows): keep it as given
            return value

    words: list[str] = []
    pending: str | None = None
    for word in argv:
        flag, eq, value = word.partition("=")
        if pending is not None:
            words.append(relative(pending, word))
            pending = None
        elif flag in PATH_OPTIONS and eq:
            words.append(f"{flag}={relative(flag, value)}")
        else:
            words.append(word)
            pending = word if word in PATH_OPTIONS else None
    return shlex.join(["python", "-m", "evolve.sweep", *words])


def git_commit() -> str | None:
    """The commit of the checkout this code runs from (``git rev-parse HEAD`` in the
    package's folder), or ``None`` when that is no git checkout or git is missing: a
    record says which code made it without making git a requirement."""
    try:
        done = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = done.stdout.strip()
    return commit if done.returncode == 0 and re.fullmatch(r"[0-9a-f]{40}", commit) else None


def study_record(invocations: list[dict[str, Any]]) -> dict[str, Any]:
    """``sweep.json``'s study-wide fields from every invocation so far (the last is this
    one): ``wall_seconds`` summed over the invocations that ran jobs, ``command`` and
    ``commit`` of the first of them (this invocation's when none ran a job), and the
    list itself."""
    worked = [i for i in invocations if int(i.get("jobs_run", 0)) > 0] or invocations[-1:]
    return {
        "wall_seconds": round(sum(float(i["wall_seconds"]) for i in worked), 1),
        "command": worked[0]["command"],
        "commit": worked[0].get("commit"),
        "invocations": invocations,
    }


def _previous_invocations(path: Path) -> list[dict[str, Any]]:
    """Earlier runs recorded in sweep.json (kept across --resume, so the wall time of the
    run that did the work is not lost)."""
    try:
        data = json.loads(path.read_text())
        return list(data.get("invocations", []))
    except (OSError, ValueError, AttributeError):
        return []


class SweepFailed(RuntimeError):
    """Some jobs failed twice; the sweep wrote nothing but the finished jobs."""

    def __init__(self, keys: list[str]) -> None:
        super().__init__(f"{len(keys)} job(s) failed twice: {', '.join(keys)}")
        self.keys = keys


def csv_text(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    """The rows as the sweep's CSV files hold them (cells by :func:`_fmt`)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt(row.get(k)) for k in columns})
    return buffer.getvalue()


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> None:
    write_text_atomic(path, csv_text(rows, columns))


def _fmt(v: Any) -> Any:
    """CSV cell: booleans as 0/1, floats to 6 significant digits, NaN and None empty."""
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return "" if v is None else v


def _write_best(
    cfg: SweepConfig,
    out: Path,
    ga_jobs: list[Job],
    res: dict[str, dict[str, Any]],
    runs: list[dict[str, Any]],
) -> dict[float, Path]:
    """Per level, the run (a row of ``runs.csv``) whose network has the highest validation
    mean fitness (Eq. 14), or without validation the highest held-out mean fitness (which
    makes that one network's held-out score optimistic; the sweep's tables pool all runs)."""
    folder = out / "best"
    folder.mkdir(parents=True, exist_ok=True)
    jobs = {(job.spec["level"], job.spec["run"]): job for job in ga_jobs}
    written: dict[float, Path] = {}
    for level in cfg.levels:
        mine = [r for r in runs if r["noise"] == level]
        validated = all(r["validation_fitness"] is not None for r in mine)
        # chosen on validation episodes, its held-out score stays unbiased
        column = "validation_fitness" if validated else "heldout_fitness"
        chosen = max(mine, key=lambda r: (r[column], -r["run"]))
        run = chosen["run"]
        fitness, success = chosen["heldout_fitness"], chosen["heldout_success"]
        job = jobs[(level, run)]
        best = res[job.key]["best"]
        rc: RunConfig = job.payload
        meta = best_metadata(rc, best)
        meta["trained_by"] = "python -m evolve.sweep"
        meta["sweep"] = {
            "kind": cfg.sweep,
            "level": level,
            "run": run,
            "runs": cfg.runs,
            "selected_by": (
                f"highest mean Eq. 14 fitness on the {cfg.validation_episodes} validation episodes"
                if validated
                else "highest mean Eq. 14 fitness on the held-out evaluation episodes"
            ),
            "heldout_mean_fitness": fitness,
            "heldout_success_rate": success,
            "heldout_seeds": [HELDOUT_BASE, HELDOUT_BASE + cfg.eval_episodes - 1],
        }
        prefix = "" if cfg.sweep == "actuation" else "perception-"
        path = folder / f"{prefix}noise-{level:.1f}.pt"
        if round(level, 1) != level:
            path = folder / f"{prefix}noise-{level:g}.pt"
        save_policy(path, entry_weights(best, cfg.ga.sigma), meta)
        written[level] = path
    return written
