"""A small, resumable job runner: pure jobs, a file per finished job, one retry.

A :class:`Job` is a pure function of its ``spec`` (equal specs give equal results), so it
can run anywhere (any backend of :mod:`evolve.core.backends`, any order).  Each finished job is
written atomically to ``<root>/<kind>/<name>.json`` together with its spec; a resumed run
skips jobs whose file holds the same spec and a result of the form that job writes
(:mod:`evolve.study.job_checks`; any other is refused in one line).  A job that raises is
reported and retried once; if it fails again it is listed in :attr:`JobStats.failed`
(nothing is silently dropped), and a job whose two attempts failed alike is logged as
such (:data:`SAME_FAILURE`).  Nothing here knows what the jobs compute:
:mod:`evolve.study.sweep` defines them.
"""

from __future__ import annotations

import json
import re
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shepherd2d.fileio import format_problem, write_text_atomic

JOB_FORMAT = "shepherd2d-sweep-job"
"""Marker of a job file."""


SAME_FAILURE = re.compile(r"^job (\S+) failed twice the same way")
"""The log line of a job whose two attempts failed with the same error: a rerun (or
``--resume``) would fail again, so nothing should advise one."""


class JobStoreError(ValueError):
    """A stored job was made from another spec; the message is one line naming the file."""


@dataclass(frozen=True)
class Job:
    """One unit of work and where its result is filed."""

    kind: str
    """Folder of the job's file (the sweep's: ``ga`` or ``eval``)."""
    name: str
    """File stem, unique within its kind."""
    spec: dict[str, Any]
    """JSON-ready description: equal specs give equal results."""
    payload: Any = None
    """What the worker needs beyond the spec (Scenario objects, chains)."""

    @property
    def key(self) -> str:
        """``kind/name``: unique among all jobs."""
        return f"{self.kind}/{self.name}"


class Guarded:
    """Picklable worker wrapper of ``execute``: an exception becomes an ``("error",
    message)`` result, so one bad job cannot sink the map; success is ``("ok", result)``."""

    def __init__(self, execute: Callable[[Job], dict[str, Any]]) -> None:
        self.execute = execute

    def __call__(self, job: Job) -> tuple[str, Any]:
        try:
            return ("ok", self.execute(job))
        except Exception as exc:
            return ("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=6)}")


class JobStore:
    """``DIR/jobs/<kind>/<name>.json``: one finished job each, written atomically.

    ``upgrade`` turns a stored spec into today's form before the comparison (e.g. filling
    in a parameter added later at the default that reproduces the old results)."""

    def __init__(
        self, root: Path, upgrade: Callable[[dict[str, Any]], dict[str, Any]] | None = None
    ) -> None:
        self.root = root
        self.upgrade = upgrade or (lambda spec: spec)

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
        if format_problem(data, marker=JOB_FORMAT, version=None, what="job file") is not None:
            return None
        stored = data.get("spec")
        if not isinstance(stored, dict) or self.upgrade(stored) != json.loads(
            json.dumps(job.spec, allow_nan=False)
        ):
            raise JobStoreError(
                f"{p}: made with other settings than this command (resume with the same "
                f"settings, or use another output folder)"
            )
        from .job_checks import result_problem  # what the job writes, field by field

        result = data.get("result")
        problem = result_problem(job, result)
        if problem is not None:
            raise JobStoreError(
                f"{p}: corrupt job file (bad field {problem}); delete it to run the job again"
            )
        return result

    def save(self, job: Job, result: dict[str, Any]) -> None:
        p = self.path(job)
        p.parent.mkdir(parents=True, exist_ok=True)
        data = {"format": JOB_FORMAT, "spec": job.spec, "result": result}
        write_text_atomic(p, json.dumps(data, allow_nan=False) + "\n")


@dataclass
class JobStats:
    """Which jobs (by key) one or more :func:`run_jobs` calls ran, skipped, retried, lost."""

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
    fn: Callable[[Job], tuple[str, Any]],
) -> dict[str, dict[str, Any]]:
    """Results by job key: stored ones (with ``resume``), the rest run, failures retried once.

    ``fn`` runs one job in a worker and returns ``("ok", result)`` or ``("error", text)``
    (see :class:`Guarded`); it must be picklable for process pools and Ray.
    """
    results: dict[str, dict[str, Any]] = {}
    todo: list[Job] = []
    for job in jobs:
        stored = store.load(job) if resume else None
        if stored is not None:
            results[job.key] = stored
            stats.skipped.append(job.key)
        else:
            todo.append(job)
    first: dict[str, str] = {}
    for attempt in (1, 2):
        if not todo:
            break
        failures = _run_batch(todo, attempt, backend, store, results, stats, log, fn)
        todo = [job for job, _ in failures]
        if todo and attempt == 1:
            first = {job.key: _first_line(err) for job, err in failures}
            stats.retried.extend(job.key for job in todo)
            log(f"retrying {len(todo)} failed job(s) once: {', '.join(j.key for j in todo)}")
        elif todo:
            stats.failed.extend(job.key for job in todo)
            for job, err in failures:
                same = first.get(job.key) == _first_line(err)
                log(f"job {job.key} failed twice{' the same way' if same else ''}:\n{err}")
    return results


def _first_line(error: str) -> str:
    return error.splitlines()[0] if error else ""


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
            secs = value.get("seconds")  # a ladder cell keeps no time: its files stay seeded
            took = "" if secs is None else f" ({secs:.1f} s)"
            log(f"  [{done}/{len(todo)}] {job.key} done{took}")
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


__all__ = [
    "JOB_FORMAT",
    "SAME_FAILURE",
    "Guarded",
    "Job",
    "JobStats",
    "JobStore",
    "JobStoreError",
    "run_jobs",
]
