"""Map-like parallel backends: where the problem's chunks of work run.

Every backend offers the same small interface (the evotorch split: the *problem* makes
picklable tasks, the backend runs them, the *searcher* never knows which ran them):

- ``map(fn, items, on_result=None) -> list`` -- ``fn`` applied to every item, results
  in item order; ``on_result(result)`` is called in the driver as each one finishes
  (progress bars).  ``fn`` must be a module-level function.
- ``chunks_for(n)`` -- how many pieces to cut ``n`` individuals into.
- ``close()`` -- release workers (also via ``with``).

Backends: :class:`InProcess` (one worker), :class:`ProcessPool` (a local
``multiprocessing`` pool of N workers with the "spawn" start method) and
:class:`RayBackend` (a Ray address, ``auto`` or ``local``; Ray is imported only then).  Tasks are
pure functions of their inputs, so every backend and worker count gives the same results.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from typing import Any

from .config import FieldError

CHUNKS_PER_WORKER = 2
"""Pieces per worker: keeps workers busy when chunks finish unevenly."""
MIN_CHUNKS = 4
"""At least this many pieces (progress-bar granularity), if there are enough individuals."""


class BackendError(FieldError):
    """A backend cannot be started; names the setting (``workers`` or ``ray``) at fault."""


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_workers(workers: int | None) -> None:
    """:class:`BackendError` unless ``workers`` is None (all cores) or at least 1; callers
    check before they touch any file."""
    if workers is not None and workers < 1:
        raise BackendError("workers", f"must be at least 1, got {workers}")


def _quiet_worker() -> None:
    """Pool workers leave Ctrl-C to the driver (which stops the pool)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _indexed(job: tuple[int, Callable[[Any], Any], Any]) -> tuple[int, Any]:
    index, fn, item = job
    return index, fn(item)


class Backend:
    """Shared behaviour; subclasses implement :meth:`_run`."""

    name = "backend"
    workers = 1

    def chunks_for(self, n: int) -> int:
        return max(1, min(n, max(MIN_CHUNKS, CHUNKS_PER_WORKER * self.workers)))

    def map(
        self,
        fn: Callable[[Any], Any],
        items: Sequence[Any],
        on_result: Callable[[Any], None] | None = None,
    ) -> list[Any]:
        results: list[Any] = [None] * len(items)
        for index, result in self._run(fn, items):
            results[index] = result
            if on_result is not None:
                on_result(result)
        return results

    def _run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Any:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> str:
        return f"{self.name} ({self.workers} worker{'s' if self.workers != 1 else ''})"


class InProcess(Backend):
    """Everything in this process, one chunk after another."""

    name = "in-process"

    def _run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Any:
        for index, item in enumerate(items):
            yield index, fn(item)


class ProcessPool(Backend):
    """A local pool of ``workers`` processes (start method "spawn" unless told otherwise).

    "spawn" starts clean interpreters, which is safe with the threads that numba, torch
    and pymunk may have started in the driver (``fork`` is not) and works the same on
    Linux, macOS and Windows.  The pool lives until :meth:`close`, so the workers'
    start-up (imports, loading compiled kernels) is paid once per run.
    """

    name = "process pool"

    def __init__(self, workers: int, start_method: str = "spawn") -> None:
        if workers < 1:
            raise BackendError("workers", f"must be at least 1, got {workers}")
        self.workers = workers
        self._ctx = multiprocessing.get_context(start_method)
        self._pool: Any = None

    def _ensure(self) -> Any:
        if self._pool is None:
            self._pool = self._ctx.Pool(self.workers, initializer=_quiet_worker)
        return self._pool

    def _run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Any:
        pool = self._ensure()
        jobs = [(i, fn, item) for i, item in enumerate(items)]
        yield from pool.imap_unordered(_indexed, jobs)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None


class RayBackend(Backend):
    """Tasks on a Ray cluster (the ``cluster`` extra).

    ``address``: ``auto`` connects to the cluster this machine belongs to (``RAY_ADDRESS``
    or a running ``ray start``) and starts a local Ray when there is none; ``local``
    always starts a local Ray with ``workers`` CPUs; anything else is a Ray address such as
    ``ray://head:10001`` or ``head:6379``.  If Ray is already initialised in this process
    it is used as it is (and left running).  Every node needs shepherd2d installed.
    """

    name = "ray"

    def __init__(self, address: str, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise BackendError(
                "ray", "Ray is not installed (pip install 'shepherd2d[cluster]')"
            ) from None
        self._ray = ray
        self._owns = False
        local = {
            "num_cpus": workers or default_workers(),
            "include_dashboard": False,
            "logging_level": "ERROR",
        }
        if not ray.is_initialized():
            try:
                if address == "local":
                    ray.init(**local)
                elif address == "auto":
                    try:
                        ray.init(address="auto", logging_level="ERROR")
                    except ConnectionError:
                        ray.init(**local)
                else:
                    ray.init(address=address, logging_level="ERROR")
            except Exception as exc:  # Ray raises many kinds; report one line
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                raise BackendError(
                    "ray",
                    f"{address}: cannot start or reach Ray ({type(exc).__name__}: {first[:150]})",
                ) from None
            self._owns = True
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote = ray.remote(num_cpus=1)(_indexed)

    def _run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Any:
        ray = self._ray
        pending = [self._remote.remote((i, fn, item)) for i, item in enumerate(items)]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
            self._owns = False


def make_backend(workers: int | None = None, ray: str | None = None) -> Backend:
    """A Ray address given: Ray; else 1 worker: in-process; else a local process pool."""
    check_workers(workers)
    if ray is not None:
        return RayBackend(ray, workers)
    n = default_workers() if workers is None else workers
    return InProcess() if n == 1 else ProcessPool(n)
