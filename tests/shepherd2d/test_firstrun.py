"""A first run that speaks: one stderr line before kernels compile on a cold cache, the
warm-up that compiles them all ahead, and silence once the cache is warm."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support import ROOT

from shepherd2d import _cache, firstrun


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty cache folder of this process's kernels, no process tree announced yet, and
    every listener this test registers gone after it."""
    from numba.core import event

    monkeypatch.setattr(_cache, "CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(firstrun, "CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(firstrun, "_listening", False)
    monkeypatch.setattr(firstrun.tempfile, "tempdir", str(tmp_path))
    for name in ("SHEPHERD2D_FIRST_RUN_TREE", "SHEPHERD2D_FIRST_RUN_STATE", "NUMBA_DISABLE_JIT"):
        monkeypatch.delenv(name, raising=False)
    before = list(event._registered["numba:compile"])
    yield tmp_path
    event._registered["numba:compile"][:] = before


def compile_something() -> None:
    """A fresh kernel compiled (numba raises its ``numba:compile`` event)."""
    import numba

    numba.njit(lambda x: x + 1)(1)


def test_an_empty_cache_is_announced_at_the_first_compile_and_once(cache: Path):
    out = io.StringIO()
    assert firstrun.announce(out) == "empty"
    assert out.getvalue() == ""  # nothing compiled yet: a refusal now says only itself
    compile_something()
    assert out.getvalue() == (
        f"compiling the simulator's kernels once for this machine, about "
        f"{firstrun.COLD_SECONDS} s (cached in {cache}; `python -m shepherd2d warmup` does it "
        "ahead)\n"
    )
    compile_something()
    again = io.StringIO()
    firstrun.announce(again)  # the same process: listening already
    compile_something()
    assert out.getvalue().count("\n") == 1 and again.getvalue() == ""


def test_the_tree_says_it_once_whichever_process_compiles_first(cache: Path, monkeypatch):
    """A worker inherits the token; the first process to compile claims it."""
    out = io.StringIO()
    firstrun.announce(out)
    token = os.environ["SHEPHERD2D_FIRST_RUN_TREE"]
    assert firstrun._claim(token)  # a worker compiled first and said it
    compile_something()
    assert out.getvalue() == ""
    monkeypatch.setattr(firstrun, "_listening", False)  # a fresh worker process
    firstrun.follow_tree()
    compile_something()
    assert out.getvalue() == ""


def test_a_partly_filled_cache_says_so_and_a_warm_one_says_nothing(cache, monkeypatch):
    (cache / "shepherd2d_x").mkdir()
    (cache / "shepherd2d_x" / "sheep.kernel-40.py311.nbi").write_bytes(b"")
    out = io.StringIO()
    assert firstrun.announce(out) == "partial"
    compile_something()
    assert out.getvalue().startswith("compiling the simulator's kernels not cached yet")
    (cache / _cache.WARM_MARKER).write_text("61.0\n")
    monkeypatch.setattr(firstrun, "_listening", False)
    monkeypatch.delenv("SHEPHERD2D_FIRST_RUN_TREE")
    out = io.StringIO()
    assert firstrun.announce(out) == "warm"
    compile_something()
    assert out.getvalue() == ""


def test_without_numba_s_jit_nothing_compiles_and_nothing_is_said(cache, monkeypatch):
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    out = io.StringIO()
    assert firstrun.announce(out) == "off" and out.getvalue() == ""


def cold_env(cache: Path) -> dict[str, str]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    for name in ("SHEPHERD2D_FIRST_RUN_TREE", "SHEPHERD2D_FIRST_RUN_STATE"):
        env.pop(name, None)
    return env


@pytest.mark.slow
@pytest.mark.parametrize(
    "command",
    [["-m", "shepherd2d", "episode", "--episodes", "0"], ["-m", "evolve", "--sigma", "-1"]],
)
def test_a_refusal_on_a_cold_cache_is_one_line(tmp_path: Path, command):
    proc = subprocess.run(
        [sys.executable, *command],
        env=cold_env(tmp_path),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize(
    "command",
    [
        ["-m", "shepherd2d", "episode"],
        ["-m", "evolve", "--workers", "1", "--out", "run"],
        ["-m", "evolve", "--workers", "2", "--out", "run"],  # the pool's workers compile
    ],
)
def test_a_cold_first_run_says_it_compiles_before_anything_else(tmp_path: Path, command):
    """The line comes first, when the command (or one of its workers) starts compiling
    (docs/install.md has how long after the start)."""
    proc = subprocess.Popen(
        [sys.executable, *command, "--no-progress", "--max-steps", "20"],
        env=cold_env(tmp_path),
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stderr.readline() if proc.stderr else ""
    finally:
        proc.kill()
        proc.wait()
    assert line.startswith("compiling the simulator's kernels once for this machine")


def test_the_warmup_compiles_everything_and_marks_the_cache_warm(capsys):
    from shepherd2d.cli import main

    assert main(["warmup"]) == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith("kernels compiled in ") and out.endswith(_cache.CACHE_DIR)
    assert _cache.cache_state() == "warm"
    assert float((Path(_cache.CACHE_DIR) / _cache.WARM_MARKER).read_text()) > 0
