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

Bounds (the machine must stay usable, whatever a caller asks for):

- A worker count lies in ``[1, max_workers()]``, :data:`WORKERS_PER_CORE` per core this
  process may use (:func:`check_workers`, used by every front end before any process or
  file is made; :class:`ProcessPool` and :func:`make_backend` check it again).
- No pool worker outlives its driver, however the driver ends (SIGKILL included): on
  Linux the kernel kills it (``PR_SET_PDEATHSIG``), everywhere a thread in the worker
  waits on its parent's sentinel and ends the worker (:func:`_worker_start`).
- A Ray address is probed before Ray is started (:func:`check_ray_address`): an address
  where no Ray cluster answers is one :class:`BackendError` within
  :data:`PROBE_SECONDS` x 2, not minutes of Ray's reconnection messages.
- A Ray task lost with its worker or node is run again (:data:`RAY_TASK_ATTEMPTS` in
  all): tasks are pure, so the retry gives the same result.
"""

from __future__ import annotations

import multiprocessing
import os
import socket
import sys
import threading
import urllib.parse
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from .config import FieldError

CHUNKS_PER_WORKER = 2
"""Pieces per worker: keeps workers busy when chunks finish unevenly."""
MIN_CHUNKS = 4
"""At least this many pieces (progress-bar granularity), if there are enough individuals."""


WORKERS_PER_CORE = 2
"""The most workers per core (:func:`max_workers`).  The work is CPU-bound, so more
workers than cores buys nothing; each worker costs about 230 MB (docs/cluster.md,
"Processes and memory"), so a count without a bound can exhaust the machine."""
RAY_TASK_ATTEMPTS = 3
"""Times a Ray task is started before its loss (worker or node died) is an error."""
PROBE_SECONDS = 5.0
"""Time allowed to connect to a Ray address, and again for its first reply."""
RAY_CLIENT_PORT = 10001
"""The port of a ``ray://HOST`` address that names none (Ray Client's default)."""
RAY_PROBE_PATH = "/ray.rpc.NodeInfoGcsService/GetClusterId"
"""The gRPC method the probe calls: the first request a Ray driver makes to the GCS."""


class BackendError(FieldError):
    """A backend cannot be started; names the setting (``workers`` or ``ray``) at fault."""


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def max_workers() -> int:
    """The largest worker count accepted: :data:`WORKERS_PER_CORE` per core this process
    may use (:func:`default_workers`)."""
    return WORKERS_PER_CORE * default_workers()


def check_workers(workers: int | None) -> None:
    """:class:`BackendError` unless ``workers`` is None (all cores) or an integer in
    ``[1, max_workers()]``; callers check before they start a process or touch a file."""
    if workers is None:
        return
    if isinstance(workers, bool) or not hasattr(workers, "__index__"):
        raise BackendError("workers", f"expected an integer, got {type(workers).__name__}")
    if workers < 1:
        raise BackendError("workers", f"must be at least 1, got {workers}")
    limit = max_workers()
    if workers > limit:
        cores = default_workers()
        raise BackendError(
            "workers",
            f"must be at most {limit} ({WORKERS_PER_CORE} per core, {cores} "
            f"core{'s' if cores != 1 else ''} here), got {workers}",
        )


def check_backend(workers: int | None = None, ray: str | None = None) -> None:
    """Everything :func:`make_backend` checks, without starting anything: the worker
    count, and with ``ray`` that Ray is installed and the address answers
    (:func:`check_ray_address`).  Front ends call it before they create any file."""
    check_workers(workers)
    if ray is not None:
        check_ray_address(ray, workers)


def _quiet_worker(parent: int, deathsig: bool) -> None:
    """Pool worker start-up: leave Ctrl-C to the driver (which stops the pool), and end
    with the driver (:func:`_worker_start`)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_start(parent, deathsig)


def _worker_start(parent: int, deathsig: bool) -> None:
    """Make this worker end when ``parent`` (the driver's pid) does, however it ends.

    ``deathsig`` (Linux, the worker's parent process is the driver): the kernel sends
    SIGKILL when the parent ends (``prctl(PR_SET_PDEATHSIG)``); if the parent ended
    before that call, the worker has been re-parented and ends now.  Everywhere: a daemon
    thread waits on the parent's sentinel (a pipe or handle that closes when the parent
    ends) and ends the worker (:func:`_watch_parent`).
    """
    if deathsig and sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl: the thread remains
            pass
        if os.getppid() != parent:
            os._exit(1)
    watcher = threading.Thread(target=_watch_parent, name="watch-parent", daemon=True)
    watcher.start()


def _watch_parent() -> None:
    """End this process (without clean-up: it computes, it writes nothing) once its
    parent has ended: multiprocessing gives every child a sentinel of its parent (spawn,
    fork and forkserver alike); without one, a change of ``os.getppid()`` (the child is
    re-parented when its parent ends) is the sign."""
    import time
    from multiprocessing.connection import wait

    sentinel = getattr(multiprocessing.parent_process(), "sentinel", None)
    if sentinel is not None:
        try:
            wait([sentinel])
        except OSError:  # pragma: no cover - a sentinel that cannot be waited on: poll
            pass
        else:
            os._exit(1)
    first = os.getppid()  # pragma: no cover - only without a sentinel
    while os.getppid() == first:  # pragma: no cover
        time.sleep(1.0)
    os._exit(1)  # pragma: no cover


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
        check_workers(workers)
        self.workers = int(workers)
        self._start_method = start_method
        self._ctx = multiprocessing.get_context(start_method)
        self._pool: Any = None

    def _ensure(self) -> Any:
        if self._pool is None:
            # PR_SET_PDEATHSIG fires when the *thread* that started the worker ends: use it
            # only when that is the main thread (whose end is the process's) and the
            # worker's parent is this process ("forkserver" workers are the server's)
            deathsig = (
                self._start_method in ("spawn", "fork")
                and threading.current_thread() is threading.main_thread()
            )
            self._pool = self._ctx.Pool(
                self.workers, initializer=_quiet_worker, initargs=(os.getpid(), deathsig)
            )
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


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise BackendError(
            "ray", "Ray is not installed (pip install 'shepherd2d[cluster]')"
        ) from None
    return ray


ADDRESS_FORMS = "auto, local, HOST:PORT (e.g. head:6379) or ray://HOST[:PORT]"
"""What ``--ray`` accepts, as the error messages say it."""


def _parse_address(address: str, label: str) -> tuple[str, str, int]:
    """``(scheme, host, port)`` of ``HOST:PORT`` (scheme ``""``: the cluster's GCS) or
    ``ray://HOST[:PORT]`` (scheme ``"ray"``: Ray Client); ``label`` names the address in
    the :class:`BackendError`."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "", address
    elif scheme != "ray":
        raise BackendError("ray", f"{label}: unknown scheme {scheme}:// (expected {ADDRESS_FORMS})")
    try:
        parts = urllib.parse.urlsplit("//" + rest)
        host, port = parts.hostname, parts.port
    except ValueError as exc:  # a port that is not a number in [0, 65535]
        raise BackendError("ray", f"{label}: {exc} (expected {ADDRESS_FORMS})") from None
    if not host or parts.path not in ("", "/") or parts.query or parts.fragment:
        raise BackendError("ray", f"{label}: not an address (expected {ADDRESS_FORMS})")
    if port is None and scheme == "ray":
        port = RAY_CLIENT_PORT
    if not port:
        raise BackendError(
            "ray", f"{label}: give the port, e.g. {host}:6379 (expected {ADDRESS_FORMS})"
        )
    return scheme, host, port


def _h2_frame(kind: int, flags: int, stream: int, payload: bytes) -> bytes:
    """One HTTP/2 frame (RFC 9113, section 4.1)."""
    return (
        len(payload).to_bytes(3, "big") + bytes([kind, flags]) + stream.to_bytes(4, "big") + payload
    )


def _hpack_literal(index: int, value: str) -> bytes:
    """A header field "literal without indexing" with a static-table name (RFC 7541,
    6.2.2); names and values here are short (< 15 and < 127 bytes)."""
    data = value.encode()
    name = bytes([index]) if index < 15 else bytes([15, index - 15])
    return name + bytes([len(data)]) + data


def _grpc_request(authority: str, path: str) -> bytes:
    """An HTTP/2 connection preface and one gRPC call of ``path`` with an empty message:
    a ``:status 200`` answer is what every gRPC server gives (Ray's GCS and Ray Client
    server are gRPC servers), and nothing else does."""
    headers = (
        bytes([0x83, 0x86])  # :method POST, :scheme http (static table 3 and 6)
        + _hpack_literal(4, path)  # :path
        + _hpack_literal(1, authority)  # :authority
        + _hpack_literal(31, "application/grpc")  # content-type
        + bytes([0, 2])
        + b"te"
        + bytes([8])
        + b"trailers"
    )
    return (
        b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"
        + _h2_frame(4, 0, 0, b"")  # SETTINGS: the defaults
        + _h2_frame(1, 4, 1, headers)  # HEADERS, END_HEADERS, stream 1
        + _h2_frame(0, 1, 1, bytes(5))  # DATA, END_STREAM: an empty gRPC message
    )


def _first_status(conn: socket.socket) -> bytes | None:
    """The first byte of the header block of the server's first HEADERS frame on stream
    1 (``0x88`` is ``:status 200``), or None if the connection ends first."""
    buffer = b""
    while True:
        while len(buffer) >= 9:
            size = int.from_bytes(buffer[:3], "big")
            if len(buffer) < 9 + size:
                break
            kind, flags = buffer[3], buffer[4]
            stream = int.from_bytes(buffer[5:9], "big") & 0x7FFFFFFF
            payload, buffer = buffer[9 : 9 + size], buffer[9 + size :]
            if kind == 7 or (kind == 3 and stream == 1):  # GOAWAY, RST_STREAM
                return None
            if kind == 1 and stream == 1:
                start = (1 + payload[0] if flags & 0x8 and payload else 0) + (
                    5 if flags & 0x20 else 0
                )  # PADDED, PRIORITY
                return payload[start : start + 1] or None
        chunk = conn.recv(65536)
        if not chunk:
            return None
        buffer += chunk
        if len(buffer) > 1 << 20:  # not an HTTP/2 server: it has said enough
            return None


def _probe(host: str, port: int, path: str = RAY_PROBE_PATH) -> str | None:
    """Why no Ray cluster answers at ``host:port``, or None if a gRPC server does: a TCP
    connection and one gRPC call (:func:`_grpc_request`), each within
    :data:`PROBE_SECONDS`.  Nothing of Ray runs, so nothing is printed."""
    try:
        conn = socket.create_connection((host, port), timeout=PROBE_SECONDS)
    except socket.gaierror:
        return f"cannot resolve host {host}"
    except ConnectionRefusedError:
        return "nothing listens there (connection refused)"
    except TimeoutError:
        return f"no answer within {PROBE_SECONDS:g} s"
    except OSError as exc:
        return f"cannot connect ({exc.strerror or exc})"
    not_ray = "something answers there, but not a Ray cluster (no gRPC server)"
    with conn:
        if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
            return None  # a TLS server cannot be asked in the clear: the connection must do
        try:
            conn.settimeout(PROBE_SECONDS)
            conn.sendall(_grpc_request(f"{host}:{port}", path))
            status = _first_status(conn)
        except TimeoutError:
            return f"no answer within {PROBE_SECONDS:g} s"
        except OSError:  # connected, then reset or closed: a server, but not a gRPC one
            return not_ray
    return None if status == b"\x88" else not_ray


def _canonical_host(host: str) -> str:
    """The host Ray connects to for ``host`` (Ray replaces the loopback address by this
    machine's address; the probe must ask the same one)."""
    try:
        from ray._private.services import resolve_ip_for_localhost

        return str(resolve_ip_for_localhost(host))
    except Exception:  # pragma: no cover - private API moved: the host as given
        return host


def resolve_ray_address(address: str) -> tuple[str | None, str]:
    """``(what to pass to ray.init, how to name it)`` for ``address``; None: start a new
    local Ray.  ``auto`` is ``RAY_ADDRESS`` when set (checked as if given), else the
    cluster this machine last joined (``ray start``) if it answers, else a local Ray."""
    if address == "local":
        return None, "local"
    label = address
    if address == "auto":
        env = os.environ.get("RAY_ADDRESS", "").strip()
        if env and env != "auto":
            if env == "local":
                return None, "local"
            address, label = env, f"auto (RAY_ADDRESS={env})"
        else:
            try:
                from ray._private.services import canonicalize_bootstrap_address

                found = canonicalize_bootstrap_address("auto")
            except Exception:  # no cluster recorded or running here
                found = None
            if not found:
                return None, "local"
            _, host, port = _parse_address(str(found), "auto")
            if _probe(_canonical_host(host), port) is not None:
                return None, "local"  # a stale record of a cluster that has stopped
            return str(found), f"auto ({found})"
    _parse_address(address, label)
    return address, label


def check_ray_address(address: str, workers: int | None = None) -> None:
    """:class:`BackendError` unless ``address`` can run tasks: Ray installed, the address
    well formed and, for a cluster, answering (:func:`_probe`); ``workers`` only with a
    local Ray (a cluster's CPUs run the tasks).  Starts nothing, writes nothing; quiet
    (Ray itself is not asked, so it prints nothing)."""
    if not isinstance(address, str) or not address.strip():
        raise BackendError("ray", f"expected {ADDRESS_FORMS}, got {address!r}")
    ray = _import_ray()
    if ray.is_initialized():
        return  # the caller's Ray is used as it is
    target, label = resolve_ray_address(address.strip())
    if target is None:
        return
    if workers is not None:
        raise BackendError(
            "workers",
            f"not used with a Ray cluster ({label}): its CPUs run the tasks; drop it, "
            f"or run on a local Ray (local)",
        )
    scheme, host, port = _parse_address(target, label)
    why = _probe(host if scheme == "ray" else _canonical_host(host), port)
    if why is not None:
        raise BackendError("ray", f"{label}: no Ray cluster at {host}:{port}: {why}")


class RayBackend(Backend):
    """Tasks on a Ray cluster (the ``cluster`` extra).

    ``address``: ``auto`` connects to the cluster this machine belongs to (``RAY_ADDRESS``
    or a running ``ray start``) and starts a local Ray when there is none; ``local``
    always starts a local Ray with ``workers`` CPUs; anything else is a Ray address such as
    ``ray://head:10001`` or ``head:6379``, probed first (:func:`check_ray_address`).  If
    Ray is already initialised in this process it is used as it is (and left running).
    Every node needs shepherd2d installed.  A task lost with its worker or node is run
    again, up to :data:`RAY_TASK_ATTEMPTS` times in all (:attr:`lost` counts the losses).
    """

    name = "ray"

    def __init__(self, address: str, workers: int | None = None) -> None:
        check_workers(workers)
        check_ray_address(address, workers)
        ray = _import_ray()
        self._ray = ray
        self._owns = False
        self.lost = 0
        if not ray.is_initialized():
            target, label = resolve_ray_address(address.strip())
            try:
                if target is None:
                    ray.init(
                        address="local",  # never a cluster found on the way
                        num_cpus=workers or default_workers(),
                        include_dashboard=False,
                        logging_level="ERROR",
                    )
                else:
                    ray.init(address=target, logging_level="ERROR")
            except Exception as exc:  # Ray raises many kinds; report one line
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                raise BackendError(
                    "ray",
                    f"{label}: cannot start or reach Ray ({type(exc).__name__}: {first[:150]})",
                ) from None
            self._owns = True
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        # Ray's own retries are off: a lost task is resubmitted here, counted and reported
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_indexed)

    def _run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        ray = self._ray
        from ray.exceptions import RayError, RayTaskError

        attempts = [1] * len(items)
        pending = {self._remote.remote((i, fn, item)): i for i, item in enumerate(items)}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                index = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except RayTaskError:
                    raise  # the task itself raised: as it would in this process
                except RayError as exc:  # the task's worker or node died, its result lost
                    why = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0][:150]}"
                    if attempts[index] >= RAY_TASK_ATTEMPTS:
                        raise BackendError(
                            "ray",
                            f"task {index + 1} of {len(items)} lost {attempts[index]} times "
                            f"({why}); finished work is kept, continue with --resume",
                        ) from None
                    attempts[index] += 1
                    self.lost += 1
                    sys.stderr.write(
                        f"warning: ray: task {index + 1} of {len(items)} lost with its worker "
                        f"or node ({type(exc).__name__}); running it again (attempt "
                        f"{attempts[index]} of {RAY_TASK_ATTEMPTS})\n"
                    )
                    pending[self._remote.remote((index, fn, items[index]))] = index
                    continue
                yield result

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
            self._owns = False


def make_backend(workers: int | None = None, ray: str | None = None) -> Backend:
    """A Ray address given: Ray; else 1 worker: in-process; else a local process pool
    (:func:`check_backend` first: a bad count or address starts nothing)."""
    check_workers(workers)
    if ray is not None:
        return RayBackend(ray, workers)
    n = default_workers() if workers is None else workers
    return InProcess() if n == 1 else ProcessPool(n)
