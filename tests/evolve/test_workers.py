"""Worker counts are bounded and no worker outlives its driver (issue 19).

- Every command and API that starts processes refuses a worker count above
  :func:`evolve.core.backends.max_workers` in one line, before any process or file.
- A pool worker ends with its driver however the driver ends: SIGKILL (no clean-up in
  the driver at all), SIGTERM and Ctrl-C (the pool is shut down as before).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import ROOT

from evolve.cli.bench import main as bench_main
from evolve.cli.evolve import main as evolve_main
from evolve.cli.sweep import main as sweep_main
from evolve.core.backends import (
    WORKERS_PER_CORE,
    BackendError,
    InProcess,
    ProcessPool,
    check_workers,
    default_workers,
    make_backend,
    max_workers,
)

TOO_MANY = max_workers() + 1
"""The bound + 1: refused (never more: a count that is accepted really starts processes)."""
EVOLVE = ["--noise", "0.6", "--population", "4", "--generations", "2", "--max-steps", "50"]
EVOLVE += ["--episodes-per-eval", "1", "--heldout", "0", "--no-video", "--no-progress"]
SWEEP = ["--quick", "--no-figures"]


# ---------------------------------------------------------------------- the bound


def test_the_bound_is_a_multiple_of_the_cores():
    assert max_workers() == WORKERS_PER_CORE * default_workers() >= 2
    check_workers(max_workers())  # the bound itself is allowed
    check_workers(None)


@pytest.mark.parametrize(
    ("value", "words"),
    [
        (TOO_MANY, f"must be at most {max_workers()} ({WORKERS_PER_CORE} per core"),
        (10**9, "must be at most"),
        (0, "must be at least 1, got 0"),
        (-3, "must be at least 1, got -3"),
        (True, "expected an integer, got bool"),
        (2.0, "expected an integer, got float"),
        ("2", "expected an integer, got str"),
    ],
)
def test_every_api_refuses_a_bad_worker_count(value, words):
    for start in (check_workers, make_backend, ProcessPool):
        with pytest.raises(BackendError) as info:
            start(value)
        assert info.value.field == "workers" and words in str(info.value)
        assert str(info.value).startswith("workers: ")


def test_a_numpy_count_within_the_bound_is_a_count():
    np = pytest.importorskip("numpy")
    with make_backend(np.int64(1)) as backend:
        assert isinstance(backend, InProcess)
    pool = ProcessPool(np.int32(2))
    assert pool.workers == 2 and pool._pool is None  # nothing started until used
    pool.close()


def _one_line(code: int, err: str) -> str:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize(
    ("main", "argv"),
    [
        (evolve_main, EVOLVE),
        (sweep_main, SWEEP),
        (sweep_main, [*SWEEP, "--sensitivity"]),
        (bench_main, ["--quick"]),
    ],
    ids=["evolve", "sweep", "sensitivity", "bench"],
)
def test_every_command_refuses_too_many_workers_before_anything(
    main, argv, tmp_path, capsys, monkeypatch
):
    out = tmp_path / "out"
    started: list[int] = []
    monkeypatch.setattr(ProcessPool, "_ensure", lambda self: started.append(1))
    extra = [] if main is bench_main else ["--out", str(out)]
    code = main([*argv, *extra, "--workers", str(TOO_MANY)])
    line = _one_line(code, capsys.readouterr().err)
    assert line == (
        f"error: --workers: must be at most {max_workers()} ({WORKERS_PER_CORE} per core, "
        f"{default_workers()} core{'s' if default_workers() != 1 else ''} here), got {TOO_MANY}"
    )
    assert not out.exists() and not started


def test_the_help_states_the_bound(capsys):
    for main in (evolve_main, sweep_main, bench_main):
        assert main(["--help"]) == 0
        assert f"at most {WORKERS_PER_CORE} per core" in " ".join(capsys.readouterr().out.split())


# ---------------------------------------------------------------------- no orphans


def _children(pid: int) -> set[int]:
    """The pids whose parent is ``pid`` (from /proc: no psutil needed)."""
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        with contextlib.suppress(OSError):  # the task ended meanwhile
            found.update(int(p) for p in task.read_text().split())
    return found


def _alive(pid: int) -> bool:
    """``pid`` exists and is not a zombie (an orphan's zombie is only waiting for init)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _start(argv: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    return subprocess.Popen(
        [sys.executable, *argv],
        cwd=cwd,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_workers(proc: subprocess.Popen, count: int) -> set[int]:
    """The driver's child processes once ``count`` pool workers have started working
    (their start-up done: past the initializer, each has used CPU time)."""
    deadline = time.monotonic() + 120
    while True:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline, "the workers did not start in time"
        kids = _children(proc.pid)
        workers = [p for p in kids if "spawn_main" in _cmdline(p)]
        if len(workers) >= count and all(_cpu_ticks(p) > 200 for p in workers):
            return kids
        time.sleep(0.1)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _cpu_ticks(pid: int) -> int:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0
    return int(fields[11]) + int(fields[12])  # utime + stime


def _gone_within(pids: set[int], seconds: float) -> set[int]:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        left = {p for p in pids if _alive(p)}
        if not left:
            return left
        time.sleep(0.05)
    return {p for p in pids if _alive(p)}


LINUX = pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
COMMANDS = {
    "evolve": [
        "-m",
        "evolve",
        "--noise",
        "0.6",
        "--population",
        "4",
        "--generations",
        "50",
        "--max-steps",
        "400",
        "--episodes-per-eval",
        "1",
        "--heldout",
        "0",
        "--no-video",
        "--no-progress",
    ],
    "sweep": [
        "-m",
        "evolve.sweep",
        "--quick",
        "--no-figures",
        "--max-steps",
        "400",
        "--generations",
        "400",
    ],
}
"""Runs of a minute or more on 2 workers: time enough to stop them while they work."""


@LINUX
@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize(
    ("signum", "status"),
    [(signal.SIGKILL, -signal.SIGKILL), (signal.SIGTERM, 143), (signal.SIGINT, 130)],
    ids=["SIGKILL", "SIGTERM", "SIGINT"],
)
def test_no_worker_outlives_its_driver(command, signum, status, tmp_path):
    argv = [*COMMANDS[command], "--workers", "2", "--out", str(tmp_path / "out")]
    proc = _start(argv, tmp_path)
    try:
        kids = _wait_for_workers(proc, 2)
        proc.send_signal(signum)  # the driver only: its workers are left to themselves
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == status, err
        assert "Traceback" not in err
        left = _gone_within(kids, 10.0)
        assert not left, f"still alive after the driver ended: {[_cmdline(p) for p in left]}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


DRIVER = """
import sys, threading, time
from evolve.core.backends import ProcessPool

pool = ProcessPool(2, start_method=sys.argv[1])
if sys.argv[2] == "thread":  # started from another thread: no PR_SET_PDEATHSIG
    starter = threading.Thread(target=pool._ensure)
    starter.start()
    starter.join()
pool.map(abs, [-1, -2, -3])
busy = pool._pool.map_async(time.sleep, [120, 120])
time.sleep(0.5)
print(*[p.pid for p in pool._pool._pool], flush=True)
busy.wait()
"""
"""A driver that starts a pool, sets both workers a long task (an idle worker would end
anyway when its task queue closes), prints their pids and waits to be killed."""


@pytest.mark.slow
@LINUX
@pytest.mark.parametrize(
    ("method", "where"),
    [("spawn", "main"), ("spawn", "thread"), ("forkserver", "main"), ("fork", "main")],
)
def test_workers_end_with_a_killed_driver_whatever_started_them(method, where, tmp_path):
    """The kernel's signal where it applies, the parent watch everywhere: a pool made
    from another thread, or by a fork server (the workers' parent is not the driver),
    still ends with the driver."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", DRIVER, method, where],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        workers = {int(p) for p in proc.stdout.readline().split()}
        assert len(workers) == 2 and all(_alive(p) for p in workers)
        proc.kill()
        proc.wait()
        left = _gone_within(workers, 10.0)
        assert not left, f"still alive after the driver was killed: {sorted(left)}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
