"""``python -m evolve.sweep``: the paper's experiments (Section V, Figures 1-5) in one command.

For every noise level, R independent GA runs (Algorithm 1 with the paper's settings), then
the best policy of every run, Strombom and CAD-SHEEP on the same held-out episodes.

Jobs.  A *GA job* is one (level, run): a whole evolution, in-process
(``make_backend(1)``), seeded by ``run_seed(base, level, run)``.  An *evaluation job* is
one (policy, level[, run]): ``--eval-episodes`` episodes on the held-out seeds
``10**9 .. 10**9 + K - 1`` (training seeds are below 10**9, see :mod:`evolve.ga`), the same
for every policy and level.  Jobs are pure functions of their spec, run on a local process
pool (``--workers``) or Ray (``--ray``), so results do not depend on where or in which
order they run.  Each finished job is written atomically to ``DIR/jobs/<kind>/<name>.json``
together with its spec; ``--resume`` skips jobs whose file holds the same spec.  A job that
raises is reported and retried once; if it fails again the sweep stops with status 1 and
names it (nothing is silently dropped).

Outputs in DIR: ``results.csv`` (one row per evaluation episode), ``summary.csv`` (per
policy and level; the R networks pooled as ``nn``), ``convergence.csv`` (per level, run
and generation), ``claims.json`` (the paper's claims tested), ``sweep.json`` (settings,
seeds, wall time), ``best/noise-X.pt`` (the best network per level) and the figures
``fig1_convergence.png`` .. ``fig5_steps_vs_cadsheep.png``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shepherd2d.cli.common import OneLineParser, add_scenario_args, scenario_from_args
from shepherd2d.fileio import OutputError, write_text_atomic
from shepherd2d.scenario import Scenario, ScenarioError

from .backends import BackendError, InProcess, make_backend
from .ga import TRAIN_SEED_LIMIT, GAConfig, replay_chain
from .run import Evolution, EvolveError, RunConfig, best_metadata

EXIT_USAGE = 2
EXIT_FAILED = 1
HELDOUT_BASE = TRAIN_SEED_LIMIT
BASELINES = ("strombom", "cadsheep")
JOB_FORMAT = "shepherd2d-sweep-job"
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
    "mean_sheep_goal",
    "mean_gcm_goal",
    "drive",
    "collect",
    "rest",
    "switches",
    "dog_path",
)
QUICK = {
    "levels": [0.0, 0.6],
    "runs": 2,
    "population": 6,
    "generations": 4,
    "episodes_per_eval": 1,
    "eval_episodes": 8,
    "max_steps": 1500,
}


class SweepError(ValueError):
    """Bad sweep input; the message is one line."""


# ---------------------------------------------------------------------- settings


def parse_levels(text: str, flag: str = "--noise-levels") -> list[float]:
    """``A:B:STEP`` (inclusive of B) or a comma list; every level in [0, 1]."""
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError
            a, b, step = (float(p) for p in parts)
            if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(step)):
                raise ValueError
            if step <= 0:
                raise SweepError(f"{flag}: STEP must be positive, got {text!r}")
            if b < a:
                raise SweepError(f"{flag}: B must be >= A in A:B:STEP, got {text!r}")
            count = math.floor((b - a) / step + 1e-9) + 1
            levels = [round(a + i * step, 6) for i in range(count)]
        else:
            levels = [float(p) for p in text.split(",")]
            if not all(math.isfinite(v) for v in levels):
                raise ValueError
    except SweepError:
        raise
    except ValueError:
        raise SweepError(
            f"{flag}: expected A:B:STEP (e.g. 0:1:0.1) or a comma list, got {text!r}"
        ) from None
    for v in levels:
        if not 0.0 <= v <= 1.0:
            raise SweepError(f"{flag}: levels must lie in [0, 1], got {v:g}")
    if len(set(levels)) != len(levels):
        raise SweepError(f"{flag}: repeated level in {text!r}")
    return levels


def run_seed(base: int, level: float, run: int) -> int:
    """GA seed of (level, run): ``base + 1000 * round(100 * level) + run``.

    Depends on the level's value, not its position, so a run keeps its seed when the
    grid changes; distinct for runs < 1000 and levels on a 0.01 grid.
    """
    return int(base) + 1000 * round(100 * level) + int(run)


def level_name(level: float) -> str:
    return f"{level:.2f}".rstrip("0").rstrip(".") if level != int(level) else f"{level:.1f}"


@dataclass(frozen=True)
class SweepConfig:
    scenario: Scenario
    """Base scenario; each level replaces the swept noise."""
    sweep: str = "actuation"
    """``actuation`` or ``perception``: which noise the levels set."""
    levels: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(11))
    runs: int = 10
    population: int = 20
    generations: int = 20
    truncation: float = 0.5
    elite: int = 1
    sigma: float = math.sqrt(0.1)
    episodes_per_eval: int = 2
    distance: str = "final"
    eval_episodes: int = 100
    seed: int = 0
    policies: tuple[str, ...] = BASELINES

    def validate(self) -> None:
        if self.runs < 1:
            raise SweepError(f"--runs: must be at least 1, got {self.runs}")
        if self.eval_episodes < 1:
            raise SweepError(f"--eval-episodes: must be at least 1, got {self.eval_episodes}")
        if self.episodes_per_eval < 1:
            raise SweepError(
                f"--episodes-per-eval: must be at least 1, got {self.episodes_per_eval}"
            )
        if self.seed < 0:
            raise SweepError(f"--seed: must be >= 0, got {self.seed}")
        if not self.levels:
            raise SweepError("--noise-levels: no level given")
        try:
            self.run_config(self.levels[0], 0).validate()
        except EvolveError as exc:
            raise SweepError(str(exc)) from None

    def scenario_at(self, level: float) -> Scenario:
        key = "actuation_noise" if self.sweep == "actuation" else "perception_noise"
        return self.scenario.replace(**{key: float(level)})

    def run_config(self, level: float, run: int) -> RunConfig:
        return RunConfig(
            scenario=self.scenario_at(level),
            ga=GAConfig(
                population=self.population,
                truncation=self.truncation,
                elite=self.elite,
                sigma=self.sigma,
                seed=run_seed(self.seed, level, run),
            ),
            generations=self.generations,
            episodes_per_eval=self.episodes_per_eval,
            distance=self.distance,
            heldout=0,
        )

    def heldout_seeds(self) -> list[int]:
        return [HELDOUT_BASE + i for i in range(self.eval_episodes)]


# ---------------------------------------------------------------------- jobs


@dataclass(frozen=True)
class Job:
    kind: str
    """``ga`` or ``eval``."""
    name: str
    """File stem, unique within its kind."""
    spec: dict[str, Any]
    """JSON-ready description: equal specs give equal results."""
    payload: Any = None
    """What the worker needs beyond the spec (Scenario objects, chains)."""

    @property
    def key(self) -> str:
        return f"{self.kind}/{self.name}"


def _ga_job(cfg: SweepConfig, level: float, run: int) -> Job:
    rc = cfg.run_config(level, run)
    spec = {"kind": "ga", "level": level, "run": run, **rc.identity()}
    spec["generations"] = rc.generations
    return Job("ga", f"noise-{level_name(level)}-run-{run}", spec, rc)


def _eval_job(
    cfg: SweepConfig, policy: str, level: float, run: int | None, chain: list[int] | None
) -> Job:
    sc = cfg.scenario_at(level)
    seeds = cfg.heldout_seeds()
    spec: dict[str, Any] = {
        "kind": "eval",
        "policy": policy,
        "level": level,
        "run": run,
        "scenario": sc.to_dict(),
        "seeds": [seeds[0], len(seeds)],
        "distance": cfg.distance,
    }
    if chain is not None:
        spec["chain"] = chain
        spec["sigma"] = cfg.sigma
    name = f"{policy}-noise-{level_name(level)}" + ("" if run is None else f"-run-{run}")
    return Job("eval", name, spec, (sc, seeds))


def execute_job(job: Job) -> dict[str, Any]:
    """Run one job (module level, picklable); returns its JSON-ready result."""
    if job.kind == "ga":
        rc: RunConfig = job.payload
        start = time.perf_counter()
        evo = Evolution(rc, _OneChunk(), progress=False, echo=lambda line: None)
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
        from policies.neural import NeuralPolicy
        from shepherd2d.runner import run_episodes

        from .problem import metrics_fitness

        scenario, seeds = job.payload
        if "chain" in job.spec:
            policy = NeuralPolicy(replay_chain(job.spec["chain"], job.spec["sigma"]))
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


def _guarded(job: Job) -> tuple[str, Any]:
    """Worker wrapper: an exception becomes a result, so one bad job cannot sink the map."""
    try:
        return ("ok", execute_job(job))
    except Exception as exc:
        return ("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=6)}")


class JobStore:
    """``DIR/jobs/<kind>/<name>.json``: one finished job each, written atomically."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def path(self, job: Job) -> Path:
        return self.root / job.kind / f"{job.name}.json"

    def load(self, job: Job) -> dict[str, Any] | None:
        """The stored result if the file exists and was made from the same spec."""
        p = self.path(job)
        if not p.is_file():
            return None
        try:
            data = json.loads(p.read_text())
        except (OSError, ValueError):
            return None  # a damaged file is rerun
        if not isinstance(data, dict) or data.get("format") != JOB_FORMAT:
            return None
        if data.get("spec") != json.loads(json.dumps(job.spec)):
            raise SweepError(
                f"{p}: made with other settings than this command (resume with the same "
                f"options, or use another --out)"
            )
        return data.get("result")

    def save(self, job: Job, result: dict[str, Any]) -> None:
        p = self.path(job)
        p.parent.mkdir(parents=True, exist_ok=True)
        data = {"format": JOB_FORMAT, "spec": job.spec, "result": result}
        write_text_atomic(p, json.dumps(data, allow_nan=False) + "\n")


@dataclass
class JobStats:
    run: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    retried: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)


def run_jobs(
    jobs: Sequence[Job],
    backend: Any,
    store: JobStore,
    *,
    resume: bool,
    stats: JobStats,
    log: Callable[[str], None],
    fn: Callable[[Job], tuple[str, Any]] = _guarded,
) -> dict[str, dict[str, Any]]:
    """Results by job key: stored ones (with ``resume``), the rest run, failures retried once."""
    results: dict[str, dict[str, Any]] = {}
    todo: list[Job] = []
    for job in jobs:
        stored = store.load(job) if resume else None
        if stored is not None:
            results[job.key] = stored
            stats.skipped.append(job.key)
        else:
            todo.append(job)
    for attempt in (1, 2):
        if not todo:
            break
        failures = _run_batch(todo, attempt, backend, store, results, stats, log, fn)
        todo = [job for job, _ in failures]
        if todo and attempt == 1:
            stats.retried.extend(job.key for job in todo)
            log(f"retrying {len(todo)} failed job(s) once: {', '.join(j.key for j in todo)}")
        elif todo:
            stats.failed.extend(job.key for job in todo)
            for job, err in failures:
                log(f"job {job.key} failed twice:\n{err}")
    return results


def _run_batch(
    todo: list[Job],
    attempt: int,
    backend: Any,
    store: JobStore,
    results: dict[str, dict[str, Any]],
    stats: JobStats,
    log: Callable[[str], None],
    fn: Callable[[Job], tuple[str, Any]],
) -> list[tuple[Job, str]]:
    """One pass over ``todo``: each success is stored as it arrives; returns the failures."""
    done = 0
    failures: list[tuple[Job, str]] = []

    def on_result(item: tuple[int, tuple[str, Any]]) -> None:
        nonlocal done
        index, (status, value) = item
        job = todo[index]
        done += 1
        if status == "ok":
            store.save(job, value)
            results[job.key] = value
            stats.run.append(job.key)
            secs = value.get("seconds", 0.0)
            log(f"  [{done}/{len(todo)}] {job.key} done ({secs:.1f} s)")
        else:
            failures.append((job, value))
            first = value.splitlines()[0] if value else "?"
            log(f"  [{done}/{len(todo)}] {job.key} FAILED (attempt {attempt}): {first}")

    backend.map(_Indexed(fn), list(enumerate(todo)), on_result=on_result)
    return failures


class _Indexed:
    """Picklable ``(index, job) -> (index, fn(job))``."""

    def __init__(self, fn: Callable[[Job], Any]) -> None:
        self.fn = fn

    def __call__(self, item: tuple[int, Job]) -> tuple[int, Any]:
        index, job = item
        return index, self.fn(job)


# ---------------------------------------------------------------------- the sweep


@dataclass
class SweepOutcome:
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
    from . import figures as figs
    from .summary import claims as make_claims
    from .summary import convergence_rows, summarise_rows

    log = log or (lambda line: print(line, flush=True))
    cfg.validate()
    start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    store = JobStore(out / "jobs")
    stats = JobStats()
    ga_jobs = [_ga_job(cfg, lv, r) for lv in cfg.levels for r in range(cfg.runs)]
    base_jobs = [_eval_job(cfg, p, lv, None, None) for lv in cfg.levels for p in cfg.policies]
    backend = make_backend(workers, ray)
    log(
        f"sweep: {cfg.scenario.name}, {cfg.sweep} noise levels {list(cfg.levels)}, "
        f"{cfg.runs} runs each; M={cfg.population}, G={cfg.generations}, "
        f"T={math.floor(cfg.truncation * cfg.population + 1e-9)}, elite {cfg.elite}, "
        f"sigma={cfg.sigma:.4g}, {cfg.episodes_per_eval} episodes/eval; held-out "
        f"{cfg.eval_episodes} episodes (seeds {HELDOUT_BASE}.."
        f"{HELDOUT_BASE + cfg.eval_episodes - 1}); "
        f"{backend.describe()}; out {out}"
    )
    with backend:
        log(f"phase 1: {len(ga_jobs)} GA jobs and {len(base_jobs)} baseline evaluations")
        res = run_jobs(ga_jobs + base_jobs, backend, store, resume=resume, stats=stats, log=log)
        nn_jobs = []
        if not stats.failed:
            for job in ga_jobs:
                chain = res[job.key]["best"]["chain"]
                nn_jobs.append(_eval_job(cfg, "nn", job.spec["level"], job.spec["run"], chain))
            log(f"phase 2: {len(nn_jobs)} evaluations of the evolved networks")
            res.update(run_jobs(nn_jobs, backend, store, resume=resume, stats=stats, log=log))
    if stats.failed:
        raise SweepFailed(stats.failed)

    rows: list[dict[str, Any]] = []
    for job in base_jobs + nn_jobs:
        sc = job.payload[0]
        for ep in res[job.key]["episodes"]:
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
            rows.append(row)
    histories = {(job.spec["level"], job.spec["run"]): res[job.key]["history"] for job in ga_jobs}
    conv = convergence_rows(histories, cfg)
    summary = summarise_rows(rows)
    claims = make_claims(rows, conv, cfg)
    _write_csv(out / "results.csv", rows, [*RESULT_COLUMNS, "fitness"])
    _write_csv(out / "summary.csv", summary, list(summary[0].keys()))
    _write_csv(out / "convergence.csv", conv, list(conv[0].keys()))
    write_text_atomic(out / "claims.json", json.dumps(claims, indent=1) + "\n")
    best = _write_best(cfg, out, ga_jobs, res, rows)
    if install is not None:
        install.mkdir(parents=True, exist_ok=True)
        for path in best.values():
            shutil.copyfile(path, install / path.name)
        log(f"installed {len(best)} policies in {install}/")
    if figures:
        figs.all_figures(out, rows, summary, conv, cfg)
    seconds = time.perf_counter() - start
    meta = {
        "config": {
            "scenario": cfg.scenario.name,
            "sweep": cfg.sweep,
            "levels": list(cfg.levels),
            "runs": cfg.runs,
            "population": cfg.population,
            "generations": cfg.generations,
            "truncation": cfg.truncation,
            "elite": cfg.elite,
            "sigma": cfg.sigma,
            "episodes_per_eval": cfg.episodes_per_eval,
            "distance": cfg.distance,
            "eval_episodes": cfg.eval_episodes,
            "base_seed": cfg.seed,
            "max_steps": cfg.scenario.max_steps,
            "fixed_actuation": cfg.scenario.actuation_noise,
            "fixed_perception": cfg.scenario.perception_noise,
        },
        "run_seeds": {
            level_name(lv): [run_seed(cfg.seed, lv, r) for r in range(cfg.runs)]
            for lv in cfg.levels
        },
        "heldout_seeds": [HELDOUT_BASE, HELDOUT_BASE + cfg.eval_episodes - 1],
        "jobs_run": len(stats.run),
        "jobs_skipped": len(stats.skipped),
        "jobs_retried": stats.retried,
        "wall_seconds": round(seconds, 1),
        "command": "python -m evolve.sweep " + " ".join(sys.argv[1:]),
    }
    previous = _previous_invocations(out / "sweep.json")
    meta["invocations"] = [
        *previous,
        {
            "wall_seconds": meta["wall_seconds"],
            "jobs_run": meta["jobs_run"],
            "jobs_skipped": meta["jobs_skipped"],
            "command": meta["command"],
            "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        },
    ]
    write_text_atomic(out / "sweep.json", json.dumps(meta, indent=1) + "\n")
    log(
        f"sweep done in {seconds:.0f} s: {len(stats.run)} jobs run, {len(stats.skipped)} "
        f"skipped (already done), {len(stats.retried)} retried; wrote {out}/"
    )
    return SweepOutcome(cfg, stats, rows, summary, conv, claims, seconds, out)


def _previous_invocations(path: Path) -> list[dict[str, Any]]:
    """Earlier runs recorded in sweep.json (kept across --resume, so the wall time of the
    run that did the work is not lost)."""
    try:
        data = json.loads(path.read_text())
        return list(data.get("invocations", []))
    except (OSError, ValueError, AttributeError):
        return []


class SweepFailed(RuntimeError):
    def __init__(self, keys: list[str]) -> None:
        super().__init__(f"{len(keys)} job(s) failed twice: {', '.join(keys)}")
        self.keys = keys


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt(row.get(k)) for k in columns})
    write_text_atomic(path, buffer.getvalue())


def _fmt(v: Any) -> Any:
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
    rows: list[dict[str, Any]],
) -> dict[float, Path]:
    """Per level, the run whose network has the highest held-out mean fitness (Eq. 14).

    Selection on the evaluation episodes makes this one network's held-out score
    optimistic; the sweep's tables pool all runs and are not affected.
    """
    from policies.neural import save_policy

    folder = out / "best"
    folder.mkdir(parents=True, exist_ok=True)
    written: dict[float, Path] = {}
    for level in cfg.levels:
        scores = {}
        for job in ga_jobs:
            if job.spec["level"] != level:
                continue
            run = job.spec["run"]
            mine = [
                r for r in rows if r["policy"] == "nn" and r["noise"] == level and r["run"] == run
            ]
            scores[run] = (
                math.fsum(r["fitness"] for r in mine) / len(mine),
                sum(bool(r["success"]) for r in mine) / len(mine),
                job,
            )
        run = max(scores, key=lambda k: (scores[k][0], -k))
        fitness, success, job = scores[run]
        best = res[job.key]["best"]
        rc: RunConfig = job.payload
        meta = best_metadata(rc, best)
        meta["trained_by"] = "python -m evolve.sweep"
        meta["sweep"] = {
            "kind": cfg.sweep,
            "level": level,
            "run": run,
            "runs": cfg.runs,
            "selected_by": "highest mean Eq. 14 fitness on the held-out evaluation episodes",
            "heldout_mean_fitness": fitness,
            "heldout_success_rate": success,
            "heldout_seeds": [HELDOUT_BASE, HELDOUT_BASE + cfg.eval_episodes - 1],
        }
        prefix = "" if cfg.sweep == "actuation" else "perception-"
        path = folder / f"{prefix}noise-{level:.1f}.pt"
        if round(level, 1) != level:
            path = folder / f"{prefix}noise-{level:g}.pt"
        save_policy(path, replay_chain(best["chain"], cfg.sigma), meta)
        written[level] = path
    return written


# ---------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m evolve.sweep", description=__doc__.splitlines()[0])
    add_scenario_args(p)
    p.add_argument(
        "--noise-levels",
        default=None,
        metavar="A:B:STEP",
        help="actuation noise levels (default 0:1:0.1), or a comma list",
    )
    p.add_argument(
        "--perception-levels",
        default=None,
        metavar="A:B:STEP",
        help="sweep perception noise instead (actuation fixed by --noise, default 0)",
    )
    p.add_argument("--runs", type=int, default=10, help="GA runs per level (default 10)")
    p.add_argument("--population", type=int, default=20, help="M (default 20)")
    p.add_argument("--generations", type=int, default=20, help="G (default 20)")
    p.add_argument(
        "--episodes-per-eval",
        type=int,
        default=2,
        help="episodes per fitness evaluation (default 2; see docs/RESULTS.md)",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=100,
        help="held-out episodes per policy, level (and run) (default 100)",
    )
    p.add_argument("--seed", type=int, default=0, help="base seed of the GA runs (default 0)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--ray", default=None, metavar="auto|local|ADDRESS", help="run on Ray")
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder")
    p.add_argument("--quick", action="store_true", help="tiny sweep (CI): 2 levels, 2 runs")
    p.add_argument("--resume", action="store_true", help="skip jobs already finished in --out")
    p.add_argument(
        "--overwrite", action="store_true", help="discard the finished jobs in --out first"
    )
    p.add_argument(
        "--install-policies",
        type=Path,
        default=None,
        metavar="DIR",
        help="also copy the best policy per level there (e.g. policies/trained)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    return p


def config_from_args(args: argparse.Namespace) -> SweepConfig:
    if args.noise_levels is not None and args.perception_levels is not None:
        raise SweepError("--noise-levels and --perception-levels: choose one")
    sweep = "perception" if args.perception_levels is not None else "actuation"
    if sweep == "actuation" and args.noise is not None:
        raise SweepError("--noise: an actuation sweep sets it per level (use --noise-levels)")
    if sweep == "perception" and args.perception_noise is not None:
        raise SweepError("--perception-noise: a perception sweep sets it per level")
    if args.runs < 1:
        raise SweepError(f"--runs: must be at least 1, got {args.runs}")
    if args.workers is not None and args.workers < 1:
        raise SweepError(f"--workers: must be at least 1, got {args.workers}")
    scenario = scenario_from_args(args)
    if sweep == "perception" and args.noise is None:
        scenario = scenario.replace(actuation_noise=0.0)
    kw: dict[str, Any] = {
        "runs": args.runs,
        "population": args.population,
        "generations": args.generations,
        "episodes_per_eval": args.episodes_per_eval,
        "eval_episodes": args.eval_episodes,
    }
    if args.perception_levels is not None:
        levels = parse_levels(args.perception_levels, "--perception-levels")
    elif args.noise_levels is not None:
        levels = parse_levels(args.noise_levels)
    else:
        levels = parse_levels("0:1:0.1")
    if args.quick:
        given = args.noise_levels is not None or args.perception_levels is not None
        levels = levels if given else list(QUICK["levels"])
        levels = levels[:2] if not given else levels
        kw = {k: QUICK[k] for k in ("runs", "population", "generations", "episodes_per_eval")}
        kw["eval_episodes"] = QUICK["eval_episodes"]
        if args.max_steps is None:
            scenario = scenario.replace(max_steps=QUICK["max_steps"])
    return SweepConfig(scenario=scenario, sweep=sweep, levels=tuple(levels), seed=args.seed, **kw)


def main(argv: Sequence[str] | None = None) -> int:
    from policies import PolicyError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        cfg = config_from_args(args)
        cfg.validate()
        if args.resume and args.overwrite:
            raise SweepError("--resume and --overwrite: choose one")
        jobs_dir = args.out / "jobs"
        if args.out.exists() and not args.out.is_dir():
            raise OutputError(f"{args.out}: exists and is not a folder")
        if jobs_dir.is_dir() and any(jobs_dir.rglob("*.json")) and not args.resume:
            if not args.overwrite:
                raise SweepError(
                    f"{args.out}: holds finished jobs; continue with --resume, discard them "
                    f"with --overwrite, or choose another --out"
                )
            shutil.rmtree(jobs_dir)
        run_sweep(
            cfg,
            args.out,
            workers=args.workers,
            ray=args.ray,
            resume=args.resume,
            install=args.install_policies,
            figures=not args.no_figures,
        )
    except (SweepError, ScenarioError, PolicyError, OutputError, EvolveError, BackendError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except SweepFailed as exc:
        sys.stderr.write(f"error: {exc}; rerun with --resume to retry them\n")
        return EXIT_FAILED
    except KeyboardInterrupt:
        sys.stderr.write("\ninterrupted; continue with the same command and --resume\n")
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
