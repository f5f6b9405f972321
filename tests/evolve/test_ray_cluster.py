"""Ray: addresses checked before anything starts, lost tasks rerun, a real two-node run.

- An address where no Ray cluster answers is one line (exit 2) within seconds, and
  nothing is created (no ``--out`` folder); so is a malformed one.
- A task whose worker dies is run again and gives the same result; one that dies every
  time is one :class:`BackendError`, not a hang.
- A sweep on a two-node local cluster (``ray.cluster_utils.Cluster``) whose worker node
  is killed while it runs a job finishes, reruns the lost job and writes the same bytes
  as the in-process run (``--workers 1``).
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from support import ROOT

from evolve.cli.evolve import main as evolve_main
from evolve.cli.sweep import main as sweep_main
from evolve.core.backends import (
    RAY_TASK_ATTEMPTS,
    BackendError,
    RayBackend,
    check_ray_address,
    make_backend,
)

ray = pytest.importorskip("ray")

EVOLVE = ["--population", "4", "--generations", "2", "--max-steps", "50", "--no-video"]
SWEEP = ["--quick", "--no-figures"]


def _closed_port() -> int:
    """A loopback port where nothing listens (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _one_line(code: int, err: str) -> str:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(autouse=True)
def _no_ray_left_running():
    """Every test leaves Ray as it found it (not initialised in this process)."""
    assert not ray.is_initialized()
    yield
    if ray.is_initialized():
        ray.shutdown()
        pytest.fail("a test left Ray initialised")


# ---------------------------------------------------------------------- addresses


@contextlib.contextmanager
def _listener(how: str) -> Iterator[str]:
    """An address with nothing there (``refused``), a server that never answers
    (``silent``), or one that answers as a web server does (``talks``)."""
    if how == "refused":
        yield f"127.0.0.1:{_closed_port()}"
        return
    # on every interface: Ray (and so the probe) asks this machine's address for 127.0.0.1
    with socket.create_server(("", 0)) as server:
        if how == "talks":

            def answer() -> None:
                with contextlib.suppress(OSError):
                    conn, _ = server.accept()
                    with conn:
                        conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")

            threading.Thread(target=answer, daemon=True).start()
        yield f"127.0.0.1:{server.getsockname()[1]}"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("main", "how", "why"),
    [
        (evolve_main, "refused", "nothing listens there (connection refused)"),
        (sweep_main, "refused", "nothing listens there (connection refused)"),
        (evolve_main, "silent", "no answer within 5 s"),
        (sweep_main, "talks", "something answers there, but not a Ray cluster"),
    ],
    ids=["evolve-refused", "sweep-refused", "evolve-silent", "sweep-talks"],
)
def test_an_address_without_a_cluster_is_one_line_and_creates_nothing(
    main, how, why, tmp_path, capsys
):
    out = tmp_path / "out"
    start = time.monotonic()
    with _listener(how) as address:
        argv = [*(EVOLVE if main is evolve_main else SWEEP), "--ray", address, "--out", str(out)]
        code = main(argv)
    seconds = time.monotonic() - start
    line = _one_line(code, capsys.readouterr().err)
    assert line.startswith(f"error: --ray: {address}: no Ray cluster at {address}: "), line
    assert why in line, line
    assert seconds < 15 and not out.exists()
    assert not ray.is_initialized()


@pytest.mark.parametrize(
    ("address", "words"),
    [
        ("head", "head: give the port, e.g. head:6379"),
        ("http://head:6379", "unknown scheme http://"),
        ("head:99999", "Port out of range"),
        ("head:abc", "Port could not be cast"),
        ("head:6379/x", "not an address"),
        (":6379", "not an address"),
        ("", "expected auto, local"),
        ("nosuch.invalid:6379", "cannot resolve host nosuch.invalid"),
    ],
)
def test_a_malformed_address_is_one_line(address, words, tmp_path, capsys):
    out = tmp_path / "out"
    line = _one_line(
        sweep_main([*SWEEP, "--ray", address, "--out", str(out)]), capsys.readouterr().err
    )
    assert line.startswith("error: --ray: ") and words in line, line
    assert not out.exists()
    with pytest.raises(BackendError) as info:
        make_backend(None, address)
    assert info.value.field == "ray" and words in str(info.value)


def test_workers_are_refused_with_a_cluster_address(tmp_path, capsys):
    address = f"127.0.0.1:{_closed_port()}"
    out = tmp_path / "out"
    code = sweep_main([*SWEEP, "--ray", address, "--workers", "2", "--out", str(out)])
    line = _one_line(code, capsys.readouterr().err)
    assert line.startswith(f"error: --workers: not used with a Ray cluster ({address})"), line
    assert not out.exists()
    with pytest.raises(BackendError) as info:
        check_ray_address(address, 2)
    assert info.value.field == "workers"


def test_a_bad_ray_address_in_the_environment_is_named(monkeypatch, capsys, tmp_path):
    address = f"127.0.0.1:{_closed_port()}"
    monkeypatch.setenv("RAY_ADDRESS", address)
    out = tmp_path / "out"
    line = _one_line(
        sweep_main([*SWEEP, "--ray", "auto", "--out", str(out)]), capsys.readouterr().err
    )
    assert line.startswith(f"error: --ray: auto (RAY_ADDRESS={address}): no Ray cluster"), line
    assert not out.exists()


# ---------------------------------------------------------------------- lost tasks


def _dies_once(item: tuple[str, int]) -> int:
    """Kill this worker process the first time (a marker file says so), then answer."""
    marker, value = item
    if not os.path.exists(marker):
        Path(marker).write_text("died once\n")
        os._exit(1)
    return value * value


def _always_dies(value: int) -> int:
    os._exit(1)


@pytest.mark.slow
def test_a_task_whose_worker_dies_is_run_again(tmp_path, capsys):
    # this module's functions travel by value: Ray's workers cannot import tests/
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(address="local", num_cpus=1, include_dashboard=False, logging_level="ERROR")
    try:
        backend = RayBackend("auto")  # the Ray of this process, as it is
        marker = str(tmp_path / "marker")
        assert backend.map(_dies_once, [(marker, 3), (str(tmp_path / "other"), 4)]) == [9, 16]
        assert backend.lost == 2  # each item died once, then ran
        err = capsys.readouterr().err
        assert "lost with its worker or node" in err and f"attempt 2 of {RAY_TASK_ATTEMPTS}" in err
        with pytest.raises(BackendError) as info:
            backend.map(_always_dies, [5])
        assert info.value.field == "ray"
        assert f"task 1 of 1 lost {RAY_TASK_ATTEMPTS} times" in str(info.value)
        backend.close()
        assert ray.is_initialized()  # not its own: left running
    finally:
        ray.shutdown()


# ---------------------------------------------------------------------- two nodes


def _children(pid: int) -> set[int]:
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        with contextlib.suppress(OSError):
            found.update(int(p) for p in task.read_text().split())
    return found


def _title(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode()
    except OSError:
        return ""


def _running_task(raylet: int) -> int | None:
    """A worker of the node whose raylet is ``raylet`` that runs a task now (Ray titles a
    worker ``ray::<function>`` while it runs one, ``ray::IDLE`` otherwise)."""
    for pid in _children(raylet):
        if _title(pid) == "ray::_indexed":
            return pid
    return None


def _freeze_a_running_task(raylet: int, proc: subprocess.Popen, deadline: float) -> int:
    """Stop (SIGSTOP) a worker of the node while it runs a task and return its pid: the
    task cannot finish, so it is certainly lost with the node."""
    while True:
        assert proc.poll() is None, "the sweep ended before a task ran on the worker node"
        assert time.monotonic() < deadline, "no task ran on the worker node in time"
        pid = _running_task(raylet)
        if pid is not None:
            os.kill(pid, signal.SIGSTOP)
            if _title(pid) == "ray::_indexed":  # stopped while still running the task
                return pid
            os.kill(pid, signal.SIGCONT)
        time.sleep(0.05)


OUTPUTS = ("results.csv", "summary.csv", "convergence.csv", "runs.csv", "claims.json")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_a_sweep_survives_the_loss_of_a_node(tmp_path, monkeypatch):
    from ray._private import ray_constants
    from ray.cluster_utils import Cluster

    reference = tmp_path / "reference"
    assert sweep_main([*SWEEP, "--workers", "1", "--out", str(reference)]) == 0
    # the nodes' workers import this checkout, as the driver does
    path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    monkeypatch.setenv("PYTHONPATH", path)
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1, "include_dashboard": False},
    )
    frozen = None
    proc = None
    try:
        node = cluster.add_node(num_cpus=1)
        raylet = node.all_processes[ray_constants.PROCESS_TYPE_RAYLET][0].process.pid
        out = tmp_path / "cluster"
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "evolve.sweep",
                *SWEEP,
                "--ray",
                cluster.address,
                "--out",
                str(out),
            ],
            cwd=tmp_path,
            env={**os.environ, "MPLBACKEND": "Agg"},
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        frozen = _freeze_a_running_task(raylet, proc, time.monotonic() + 120)
        cluster.remove_node(node, allow_graceful=False)
        os.kill(frozen, signal.SIGKILL)  # stopped processes may miss the node's end
        log, err = proc.communicate(timeout=240)
        assert proc.returncode == 0, err
        assert "lost with its worker or node" in err and "running it again" in err, err
        assert "Traceback" not in err
        assert "12 jobs run, 0 skipped (already done), 0 retried" in log, log
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.communicate()
        if frozen is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(frozen, signal.SIGKILL)
        cluster.shutdown()
    for name in OUTPUTS:
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    for pt in sorted((reference / "best").glob("*.pt")):
        assert (out / "best" / pt.name).read_bytes() == pt.read_bytes(), pt.name
